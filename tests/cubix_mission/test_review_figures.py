"""Review figures and the Foxglove layout, on the synthetic logs of test_review.py."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.review import FIGURE_NAMES, load_run, summarize
from cubix_mission.schemas import topic_definition
from tests.cubix_mission.test_review import ROOT, write_drone_run, write_failed_run


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory) -> Path:
    return write_failed_run(tmp_path_factory.mktemp("figures") / "failed.mcap")


# -- figures and the Foxglove layout ---------------------------------------------------------


def _assert_png_has_content(path: Path) -> None:
    from matplotlib.image import imread

    image = imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 500
    assert float(np.std(image[..., :3])) > 0.05  # not a blank canvas


def test_figures_of_a_pose_run_and_a_drone_run(capsys, tmp_path, failed_run):
    plots = tmp_path / "plots"
    assert main(["review", str(failed_run), "--plots", str(plots), "--json"]) == 0
    assert "figures:" in capsys.readouterr().err
    assert sorted(p.name for p in plots.iterdir()) == ["pose.png", "residual.png", "tensions.png"]
    for png in plots.iterdir():
        _assert_png_has_content(png)
    run = load_run(write_drone_run(tmp_path / "drone.mcap"))
    from cubix_mission.review import write_figures

    written = write_figures(run, summarize(run), tmp_path / "drone_plots")
    assert [p.name for p in written] == ["drones_top.png"]
    _assert_png_has_content(written[0])
    assert set(FIGURE_NAMES) >= {p.name for p in written}


def test_plots_into_a_file_path_exits_2(capsys, tmp_path, failed_run):
    blocker = tmp_path / "plots"
    blocker.write_text("a file, not a directory")
    assert main(["review", str(failed_run), "--plots", str(blocker)]) == 2
    assert "cannot write figures into" in capsys.readouterr().err


def _paths_in_layout(layout: dict) -> list[str]:
    out = []
    for config in layout["configById"].values():
        out += [p["value"] for p in config.get("paths", [])]
        for key in ("topicPath", "topicToRender"):
            if key in config:
                out.append(config[key])
        out += list(config.get("topics", {}))
        if config.get("imageMode", {}).get("imageTopic"):
            out.append(config["imageMode"]["imageTopic"])
    return out


def _field_exists(schema: dict, dotted: str) -> bool:
    node = schema
    for part in dotted.split("."):
        name = part.split("[")[0]
        if node.get("type") == "array":
            node = node["items"]
        props = node.get("properties", {})
        if name not in props:
            return False
        node = props[name]
    return True


def test_foxglove_layout_panels_topics_and_fields_exist():
    layout = json.loads((ROOT / "docs" / "foxglove-layout.json").read_text())

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    panels = leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert {"3D", "Plot", "RosOut", "Image", "StateTransitions"} <= kinds
    three_d = next(c for k, c in layout["configById"].items() if k.startswith("3D!"))
    assert three_d["followTf"] == "world"  # the frame every scene entity is drawn in
    assert {"/scene", "/scene/static"} <= set(three_d["topics"])
    for path in _paths_in_layout(layout):
        topic, _, fields = path.partition(".")
        definition = topic_definition(topic)
        assert definition is not None, f"{path}: not a project topic"
        if fields:
            assert _field_exists(definition.schema, fields), f"{path}: no such field"


def test_docs_figure_exists():
    text = (ROOT / "docs" / "reviewing-runs.md").read_text()
    for image in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text):
        assert (ROOT / "docs" / image).is_file(), image
    assert "img/frame_8wire_pose.png" in text
