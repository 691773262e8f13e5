"""Review figures and the Foxglove layout, on small synthetic logs (test_review.py's and a
direct-tension one written here): which figures each log kind gets, the plotted data against
an independent computation from the messages, legends of what occurs, formats and dpi."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from cubix_mission.cli import main
from cubix_mission.log import LogReader, RunLogger
from cubix_mission.review import FIGURE_NAMES, load_run, summarize, write_figures
from cubix_mission.review.figures import _draw, _wanted
from cubix_mission.schemas import topic_definition
from tests.cubix_mission.test_review import (
    ROOT,
    WINCHES,
    WIRES,
    _meta,
    _step,
    write_drone_run,
    write_failed_run,
)

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("review_figures")


@pytest.fixture(scope="module")
def failed_run(tmp_path_factory) -> Path:
    return write_failed_run(tmp_path_factory.mktemp("figures") / "failed.mcap")


def write_direct_run(path: Path) -> Path:
    """Direct tension control (no reference, no wrench), 2 s at 50 Hz: all four wires
    commanded 20 N (true 19 N), winches 1 and 3 with the same wire length."""
    text = "name: direct\nwires:\n" + "".join(
        f"  - {{name: {w}, winch: {k}}}\n" for w, k in zip(WIRES, WINCHES, strict=True)
    )
    text += "steps:\n  - set_tensions: {name: pull}\n"
    zero = [0.0] * 3
    with RunLogger(path, metadata=_meta(text)) as log:
        _step(log, 0.0, 0, "pull", "set_tensions", "started")
        for k in range(100):
            t = k * 0.02
            lengths = [1.0 + 0.01 * w * t for w in range(8)]
            lengths[3] = lengths[1]
            state = {"t": t, "position": [0.0, -0.5 + 0.5 * t, 0.4], "rpy": zero}
            state |= {"quat_xyzw": [0.0, 0.0, 0.0, 1.0], "linear_velocity": zero}
            state |= {"angular_velocity": zero, "wire_lengths": lengths}
            log.write("/cubix/state", t, state | {"wire_speeds": [0.01] * 8, "odometry_ok": True})
            tension = {"t": t, "wires": list(WIRES), "reference": [20.0] * 4, "final": [20.0] * 4}
            tension |= {"min": [5.0] * 4, "max": [180.0] * 4, "saturated_low": [False] * 4}
            tension |= {"saturated_high": [False] * 4, "status": "direct", "solve_time_us": 0.0}
            log.write("/cubix/tension", t, tension)
            truth = {"t": t, "position": state["position"], "quat_xyzw": [0, 0, 0, 1]}
            truth |= {"linear_velocity": zero, "angular_velocity": zero, "tensions": [19.0] * 8}
            truth |= {"unstretched_lengths": [1.0] * 8, "attached": [True] * 8}
            truth |= {"anchors": [{"x": 0.0, "y": 0.0, "z": 1.0}] * 8, "broken": [False] * 8}
            truth |= {"exit_points": [{"x": 0.0, "y": 0.0, "z": 0.5}] * 8, "payloads": []}
            log.write("/sim/truth", t, truth)
        _step(log, 2.0, 0, "pull", "set_tensions", "succeeded")
    return path


@pytest.fixture(scope="module")
def direct_run(tmp_path_factory) -> Path:
    return write_direct_run(tmp_path_factory.mktemp("figures") / "direct.mcap")


@pytest.fixture(scope="module")
def drone_run(tmp_path_factory) -> Path:
    return write_drone_run(tmp_path_factory.mktemp("figures") / "drone.mcap")


def _figures(path: Path) -> dict:
    """Figure kind -> the drawn matplotlib figure, for every kind the log supports."""
    run = load_run(path)
    doc = summarize(run)
    return {kind: _draw(kind, run, doc) for kind, wanted in _wanted(run, doc).items() if wanted}


def _legend_labels(fig) -> set[str]:
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes)]
    return {t.get_text() for lg in legends if lg is not None for t in lg.get_texts()}


def _data_labels(fig) -> set[str]:
    """Labels of the lines (with finite data) and collections drawn in ``fig``'s axes."""
    out = set()
    for ax in fig.axes:
        for line in ax.get_lines():
            if np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any():
                out.add(line.get_label())
        out |= {c.get_label() for c in ax.collections}
    return out


# -- which figures for which log -------------------------------------------------------------


@pytest.mark.parametrize(
    "log, kinds",
    [
        ("direct_run", {"position", "tensions", "winches"}),
        ("drone_run", {"drones_time", "drones_top"}),
    ],
)
def test_each_log_kind_gets_the_figures_of_its_data(request, tmp_path, log, kinds):
    run = load_run(request.getfixturevalue(log))
    written = write_figures(run, summarize(run), tmp_path / "plots")
    assert {p.stem for p in written} == kinds
    assert {p.name for p in written} <= set(FIGURE_NAMES)
    for png in written:
        _assert_png_has_content(png)


# -- plotted data ----------------------------------------------------------------------------


def _line(fig, ylabel: str, label: str):
    (ax,) = [ax for ax in fig.axes if ax.get_ylabel() == ylabel]
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return line


def test_tracking_error_panel_plots_the_logged_error_in_mm(failed_run):
    fig = _figures(failed_run)["tracking_error"]
    reader = LogReader(failed_run).open()
    ref = {round(t, 6): m["position"] for t, m in reader.read_topic("/cubix/reference")}
    states = reader.read_topic("/cubix/state")
    t_want = np.array([t for t, _ in states])
    want = np.array([1e3 * (np.array(m["position"]) - ref[round(t, 6)]) for t, m in states])
    for j, axis in enumerate("xz"):
        line = _line(fig, f"e {axis} [mm]", "estimate - q_ref")
        np.testing.assert_allclose(line.get_xdata(), t_want, atol=1e-9)
        np.testing.assert_allclose(line.get_ydata(), want[:, 2 * j], atol=1e-6)
    # move_a: x error 3 mm, z error 4 mm sin(2 pi t): the plotted range says so
    z = _line(fig, "e z [mm]", "estimate - q_ref").get_ydata()
    assert np.nanmax(z) == pytest.approx(4.0, rel=1e-3)
    # the per-step RMS bar of move_a in x sits at 3 mm over [0.5, 2.5]
    (ax,) = [ax for ax in fig.axes if ax.get_ylabel() == "e x [mm]"]
    (bars,) = [c for c in ax.collections if c.get_label() == "RMS per step (estimate)"]
    segments = [s for s in bars.get_segments() if s[0][0] == pytest.approx(0.5)]
    assert segments[0][:, 1] == pytest.approx([3.0, 3.0])
    assert segments[0][1][0] == pytest.approx(2.5)


def test_step_labels_are_horizontal_and_do_not_overlap(failed_run):
    fig = _figures(failed_run)["pose"]
    fig.draw_without_rendering()
    band = fig.axes[0]
    texts = [t for t in band.texts if t.get_text()]
    assert [t.get_text() for t in texts] == ["tie", "move_a", "traverse"][-len(texts) :]
    assert len(texts) >= 2 and all(t.get_rotation() == 0 for t in texts)
    boxes = sorted((t.get_window_extent() for t in texts), key=lambda b: b.x0)
    for left, right in zip(boxes, boxes[1:], strict=False):
        assert left.x1 <= right.x0


# -- legends list what occurs ----------------------------------------------------------------


def test_legends_list_only_what_occurs(failed_run, direct_run):
    pose = _figures(failed_run)
    assert {"a wire on f_max", "wrench not realised"} <= _legend_labels(pose["pose"])
    assert {"on f_max", "on f_min", "true (simulator)"} <= _legend_labels(pose["tensions"])
    direct = _figures(direct_run)
    proxies = {"estimate", "truth (simulator)"}  # line styles explained in position.png
    for kind, fig in direct.items():
        labels = _legend_labels(fig)
        assert not labels & {"a wire on f_max", "wrench not realised", "on f_max", "on f_min"}
        assert labels - proxies <= _data_labels(fig), kind
    # coinciding curves are one entry: all wires commanded 20 N, winches 1 and 3 equally long
    assert "f_ref" not in _legend_labels(direct["tensions"])  # f_ref = f_final throughout
    winch_labels = _legend_labels(direct["winches"])
    assert "a = b" in winch_labels and "a" not in winch_labels


# -- formats and resolution ------------------------------------------------------------------


def test_svg_and_dpi_options(capsys, tmp_path, direct_run):
    from matplotlib.image import imread

    sizes = {}
    for dpi in (60, 120):
        out = tmp_path / f"dpi{dpi}"
        args = ["review", str(direct_run), "--plots", str(out), "--dpi", str(dpi)]
        formats = ("png", "svg") if dpi == 60 else ("png",)  # the size needs PNGs only
        assert (
            main([*args, *(["--format", "png,svg", "--format", "svg"] if dpi == 60 else [])]) == 0
        )
        names = sorted(p.name for p in out.iterdir())
        assert names == sorted(
            f"{k}.{f}" for k in ("position", "tensions", "winches") for f in formats
        )
        if dpi == 60:
            assert (out / "tensions.svg").read_text().lstrip().startswith("<?xml")
        sizes[dpi] = imread(out / "tensions.png").shape[:2]
    ratio = np.array(sizes[120]) / np.array(sizes[60])
    np.testing.assert_allclose(ratio, 2.0, rtol=0.03)
    assert "figures:" in capsys.readouterr().out


@pytest.mark.parametrize(
    "option, message",
    [(["--format", "pdf"], "is not a figure format"), (["--dpi", "0"], "dpi must be an integer")],
)
def test_bad_format_or_dpi_exits_2(capsys, tmp_path, direct_run, option, message):
    with pytest.raises(SystemExit) as e:
        main(["review", str(direct_run), "--plots", str(tmp_path), *option])
    assert e.value.code == 2
    assert message in capsys.readouterr().err


# -- figures and the Foxglove layout ---------------------------------------------------------


def _assert_png_has_content(path: Path) -> None:
    from matplotlib.image import imread

    image = imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 500
    assert float(np.std(image[..., :3])) > 0.05  # not a blank canvas


def test_figures_of_a_pose_run_from_the_command_line(capsys, tmp_path, failed_run):
    """``review --plots --json``: the figures are written and listed on standard error
    (standard output is the JSON). The drone run's figures are drawn by
    ``test_each_log_kind_gets_the_figures_of_its_data``."""
    plots = tmp_path / "plots"
    assert main(["review", str(failed_run), "--plots", str(plots), "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["outcome"] == "failed"
    expected = ["pose.png", "residual.png", "tensions.png", "tracking_error.png", "winches.png"]
    assert sorted(p.name for p in plots.iterdir()) == expected
    assert all(name in out.err for name in expected) and "figures:" in out.err
    for png in plots.iterdir():
        _assert_png_has_content(png)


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


def test_narrow_steps_get_a_number_or_nothing_and_a_key():
    from cubix_mission.review.figures_style import draw_step_band, paper_figure

    names = [
        ("approach", 0.0, 10.0),
        ("grab", 10.0, 10.4),
        ("g", 10.4, 10.45),
        ("lift", 10.45, 20.0),
    ]
    steps = [{"index": k, "name": n, "start": a, "end": b} for k, (n, a, b) in enumerate(names)]
    fig, band, _ = paper_figure(1)
    draw_step_band(band, {"steps": steps, "log": {"last_time": 20.0}})
    fig.draw_without_rendering()
    texts = [t for t in band.texts if t.get_text()]
    assert [t.get_text() for t in texts] == ["approach", "2", "lift"]  # "g" has no room at all
    assert band.get_title(loc="left") == "steps: 2 grab, 3 g"
    boxes = sorted((t.get_window_extent() for t in texts), key=lambda b: b.x0)
    for left, right in zip(boxes, boxes[1:], strict=False):
        assert left.x1 <= right.x0
