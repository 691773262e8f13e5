"""The mission YAML loader: libyaml's scanner and parser under our own composer give
the same data and the same line of every field as the all-Python loader, and keep its
refusals (aliases, deep nesting) as clean errors."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from cubix_mission import yaml_loader, yamlio
from cubix_mission.errors import MissionError

ROOT = Path(__file__).resolve().parents[2]
FILES = sorted((ROOT / "missions").glob("*.yaml")) + [ROOT / "cubix_mission/data/cubix.yaml"]


def _python_load(text: str):
    loader = yaml_loader._NoAliasLoader(text)
    try:
        lines: dict = {}
        return yaml_loader._construct(loader.get_single_node(), (), lines, 0, loader), lines
    finally:
        loader.dispose()


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_libyaml_loader_gives_the_python_loaders_data_and_lines(path):
    assert yaml_loader._LOADER is not yaml_loader._NoAliasLoader  # libyaml is there (PyYAML wheels)
    doc = yamlio.load_yaml(path)
    data, lines = _python_load(path.read_text())
    assert doc.data == data and doc.lines == lines
    assert len(lines) > 20


@pytest.mark.parametrize(
    "text, message",
    [
        ("a: &x [1, 2]\nb: *x\n", r"m.yaml:2: YAML error: aliases \(\*name\) are not allowed"),
        (
            "a: 1\nb:\n  - " + "[" * 5000 + "]" * 5000 + "\n",
            # libyaml >= 0.2.6 refuses first (its own bound, while scanning ahead)
            r"m.yaml:3: YAML error: (nesting deeper than 40 levels|exceeded maximum nesting)",
        ),
        (
            "a: 1\n" + "".join(f"{' ' * i}k{i}:\n" for i in range(60)) + " " * 60 + "v: 1\n",
            "m.yaml:42: YAML error: nesting deeper than 40 levels",  # k40: level 41
        ),
        ("a: 1\n  b: 2\n", "m.yaml:2: YAML error: mapping values are not allowed"),
    ],
)
@pytest.mark.parametrize("loader", ["libyaml", "python"])
def test_refusals_name_the_line(text, message, loader, monkeypatch):
    """The same refusal at the same line with libyaml's parser or PyYAML's own: a
    libyaml without a nesting bound (0.2.5) must not end in a RecursionError."""
    if loader == "python":
        monkeypatch.setattr(yaml_loader, "_LOADER", yaml_loader._NoAliasLoader)
    with pytest.raises(MissionError) as e:
        yamlio.load_yaml("m.yaml", text=text)
    assert re.match(message, str(e.value)), str(e.value)
