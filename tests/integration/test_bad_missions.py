"""Broken mission files: exit 2, no traceback, file:line and field path in the message."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from cubix_mission.cli import main

ROOT = Path(__file__).resolve().parents[2]
GOOD = (ROOT / "missions" / "outdoor_trees.yaml").read_text()


def variant(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


CASES = [
    # (mission text, expected field path, expected message part, line of the problem)
    (
        variant("      ramp: 12.0", "      ramp: twelve"),
        "steps[3].tension.ramp",
        "expected a number",
        "      ramp: twelve",
    ),
    (
        variant("      ramp: 4.0\n      hold: 4.0", "      ramp: 4.0\n      hold: -4.0"),
        "steps[2].tension.hold",
        "must be >= 0.0",
        "      hold: -4.0",
    ),
    (
        variant("anchor: right_tree.east}", "anchor: right_tree.north}"),
        "wires[0].anchor",
        "unknown anchor 'right_tree.north'",
        "  - {name: right_e, winch: 0, anchor: right_tree.north}",
    ),
    (
        variant("targets: {left_w: 11.3,", "targets: {left_x: 11.3,"),
        "steps[4].tension.targets.left_x",
        "unknown wire 'left_x'",
        "      targets: {left_x",
    ),
    (
        variant("seed: 0\n", "seed: 0\ncolour: red\n"),
        "colour",
        "unknown key 'colour'",
        "colour: red",
    ),
    (
        variant("  - tension_up:", "  - tension_upp:"),
        "steps[1].tension_upp",
        "unknown step kind 'tension_upp'",
        "  - tension_upp:",
    ),
    (variant("winch: 3,", "winch: 9,"), "wires[3].winch", "must be <= 7", "  - {name: left_e"),
    (
        variant(
            "      targets: {left_w: 11.3, left_e: 11.3, right_e: 17.0",
            "      targets: {left_w: 11.3, left_e: 11.3, right_e: 200.0",
        ),
        "steps[4].tension.targets.right_e",
        "must be <= 180.0",
        "      targets: {left_w: 11.3",
    ),
    (
        variant("name: outdoor_trees\n", "name: outdoor_trees\nname: again\n"),
        "",
        "duplicate key 'name'",
        "name: again",
    ),
]


@pytest.mark.parametrize("text,field,message,line_text", CASES)
def test_broken_file_exits_2_naming_file_line_and_field(
    tmp_path, capsys, text, field, message, line_text
):
    path = tmp_path / "broken.yaml"
    path.write_text(text)
    line = text.splitlines().index(next(x for x in text.splitlines() if x.startswith(line_text)))
    for command in ("check", "run"):
        code = main(
            [command, str(path), "--log", str(tmp_path / "x.mcap")]
            if command == "run"
            else [command, str(path)]
        )
        err = capsys.readouterr().err
        assert code == 2
        assert "Traceback" not in err
        assert f"broken.yaml:{line + 1}:" in err, err
        assert field in err and message in err, err
    assert not (tmp_path / "x.mcap").exists()  # nothing ran


def test_all_errors_reported_at_once(tmp_path, capsys):
    text = variant("      ramp: 12.0", "      ramp: twelve").replace("winch: 3,", "winch: 9,")
    path = tmp_path / "two.yaml"
    path.write_text(text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "2 problem(s)" in err and "steps[3].tension.ramp" in err and "wires[3].winch" in err


@pytest.mark.parametrize(
    "text,message",
    [
        ("steps: [\n", "YAML error"),
        ("a: &x [1]\nb: *x\n", "aliases"),
        ("", "expected a mapping"),
        ("- 1\n- 2\n", "expected a mapping"),
    ],
)
def test_yaml_level_errors(tmp_path, capsys, text, message):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and str(path) in err


def test_missing_file_and_no_traceback_from_the_console_script(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "cubix_mission.cli", "run", str(tmp_path / "nope.yaml")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "cannot read file" in proc.stderr and "Traceback" not in proc.stderr
    assert re.search(r"nope\.yaml", proc.stderr)
