"""Preflight check: flags unflyable missions with the wire, the limit and the place."""

from pathlib import Path

import pytest

from cubix_mission.cli import main
from cubix_mission.mission.schema import load_mission
from cubix_mission.preflight import check_mission

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
FRAME = (MISSIONS / "frame_8wire.yaml").read_text()


def variant(tmp_path, *pairs):
    text = FRAME
    for old, new in pairs:
        assert old in text, old
        text = text.replace(old, new, 1)
    p = tmp_path / "variant.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("name", ["frame_8wire", "outdoor_trees"])
def test_shipped_missions_are_flyable(name, capsys):
    report = check_mission(load_mission(MISSIONS / f"{name}.yaml"))
    assert report.flyable, report.format()
    assert main(["check", str(MISSIONS / f"{name}.yaml")]) == 0


def test_path_through_a_wrench_infeasible_pose_is_flagged(tmp_path, capsys):
    # Paper's red circle: start the lift at (-0.22, 0, .) where the lower-left wires
    # cannot pull hard enough; the check names the place and the limiting wires.
    p = variant(
        tmp_path,
        ("position: [0.0, 0.0, 0.13]   # resting", "position: [-0.22, 0.0, 0.13]   #"),
        ("      to: {position: [0.0, 0.0, 0.30]}", "      to: {position: [-0.22, 0.0, 0.30]}"),
    )
    report = check_mission(load_mission(p))
    assert not report.flyable
    bad = next(s for s in report.steps if not s.ok)
    assert bad.name == "lift_off"
    assert "wrench-infeasible" in bad.problems[0]
    assert "(-0.220, 0.000, 0.130) m" in bad.problems[0]
    assert "w1 on f_min" in bad.problems[0]
    assert bad.worst_margin < -20
    assert main(["check", str(p)]) == 1
    assert main(["run", str(p), "--log", str(tmp_path / "x.mcap")]) == 1
    assert "refusing to run" in capsys.readouterr().err
    assert not (tmp_path / "x.mcap").exists()


def test_too_fast_move_names_the_wire_and_the_shortest_duration(tmp_path):
    p = variant(
        tmp_path,
        (
            "      to: {position: [0.0, 0.0, 0.70]}   # stay above the platform's "
            "edge\n      duration: 2.5",
            "      to: {position: [0.0, 0.0, 0.70]}\n      duration: 0.5",
        ),
    )
    report = check_mission(load_mission(p))
    bad = next(s for s in report.steps if not s.ok)
    assert bad.name == "clear_the_box"
    assert "above the winding speed 242 mm/s" in bad.problems[0]
    assert "shortest feasible duration" in bad.problems[0]


def test_wire_through_the_body_and_too_long_wires(tmp_path):
    # A yaw of 90 degrees turns the exit points a quarter turn: wires cut across the cube.
    p = variant(
        tmp_path,
        (
            "      to: {position: [0.0, 0.0, 0.45]}",
            "      to: {position: [0.0, 0.0, 0.45], rpy_deg: [0, 0, 90]}",
        ),
    )
    bad = [s for s in check_mission(load_mission(p)).steps if not s.ok]
    assert any("passes through the body" in msg for s in bad for msg in s.problems)
    far = FRAME.replace("size: [1.0, 1.0, 1.0]", "size: [8.0, 8.0, 8.0]")
    q = tmp_path / "far.yaml"
    q.write_text(far)
    msgs = [m for s in check_mission(load_mission(q)).steps for m in s.problems]
    assert any("more than the 5.3 m on its drum" in m for m in msgs)


def test_wire_through_a_pillar_fails_and_through_a_platform_top_warns(tmp_path):
    text = FRAME.replace(
        "  platforms:",
        "  pillars:\n    - {name: post, position: [0.3, 0.3], size: [0.1, 0.1], z_bottom: 0.0, "
        "z_top: 1.0}\n  platforms:",
    )
    p = tmp_path / "post.yaml"
    p.write_text(text)
    report = check_mission(load_mission(p))
    assert not report.flyable
    msgs = [m for s in report.steps for m in s.problems]
    assert any("passes through post" in m for m in msgs)
    notes = [
        n for s in check_mission(load_mission(MISSIONS / "frame_8wire.yaml")).steps for n in s.notes
    ]
    assert any("top of platform platform" in n for n in notes)


FLYING = (MISSIONS / "flying_anchors.yaml").read_text()


def test_flying_anchor_wraps_are_checked(tmp_path):
    assert check_mission(load_mission(MISSIONS / "flying_anchors.yaml")).flyable
    # pillars 0.5 m apart between faces: two drones at 0.4 m clearance would meet
    close = FLYING.replace("position: [0.0, -1.4]", "position: [0.0, 0.2]")
    p = tmp_path / "close.yaml"
    p.write_text(close)
    report = check_mission(load_mission(p))
    msgs = [m for s in report.steps for m in s.problems]
    assert any("their paths can meet" in m for m in msgs), msgs
    assert any("passes 0.00 m from pillar" in m or "from pillar pillar_" in m for m in msgs)
    notes = [
        n
        for s in check_mission(load_mission(MISSIONS / "flying_anchors.yaml")).steps
        for n in s.notes
    ]
    assert any("m wound =" in n for n in notes)  # drum budget incl. the wound part


def test_wound_wire_counts_against_the_drum(tmp_path):
    far = FLYING.replace("position: [0.0, 1.4]", "position: [0.0, 3.6]")
    p = tmp_path / "far.yaml"
    p.write_text(far)
    msgs = [m for s in check_mission(load_mission(p)).steps for m in s.problems]
    assert any("wound round it), more than the 5.3 m on its drum" in m for m in msgs), msgs
