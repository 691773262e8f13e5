"""One hostile mission per problem named in issue 14 item 4, through the CLI
(``main(["check", ...])`` in-process): exit 2 with ``file:line: field: message`` at
the field's own line, or exit 1 naming why the mission cannot be flown."""

from __future__ import annotations

import pytest

from cubix_mission.cli import main
from tests.cubix_mission.test_fuzz_hostile_missions import FLY, FRAME, OT, sub, time_limit

TIE = "  - attach_anchor: {name: tie_wires, wires: all, slack: 0.05}\n"
TAKE_UP = "  - tension_up: {name: take_up_slack, wires: all, tension: 8.0, timeout: 30}\n"
HOOK = "  - attach_payload: {name: hook_box, payload: box, max_distance: 0.03}\n"
LIFT = (
    "  - move:\n      name: lift_off\n      to: {position: [0.0, 0.0, 0.30]}\n      duration: 3.0\n"
)
TWO_MOVES = (
    "  - parallel:\n      steps:\n"
    "        - move: {name: up_a, to: {position: [0.0, 0.0, 0.30]}, duration: 3.0}\n"
    "        - move: {name: up_b, to: {position: [0.0, 0.0, 0.35]}, duration: 3.0}\n"
)
POLE = "  trees:\n    - {name: pole, position: [0.05, 0.0], radius: 0.03, anchors: []}\n"
START_OT = "position: [0.0, -0.5, 0.13]"
WIRE0 = "{winch: 0, anchor: frame.bottom_px_py}"
DRONE_A = "start: {position: [0.5, 0.4, 0.0], yaw_deg: 90}"
TAG_0_AGAIN = '        - {id: 0, face: "+x", size: 0.12, height: 1.77}\n        - {id: 5'

# (id, mission text, field path, message, text that starts the field's line)
MALFORMED = [
    (
        "seed_4301_digits",
        sub(OT, "seed: 0", "seed: " + "9" * 4301),
        "seed",
        "integer of 4301 digits is too long",
        "seed: 999",
    ),
    (
        "float_field_400_digits",
        sub(OT, "seed: 0\n", "seed: 0\nmax_duration: " + "9" * 400 + "\n"),
        "max_duration",
        "must be <= 86400.0 s, got an integer of 400 digits",
        "max_duration:",
    ),
    (
        "position_1e308",
        sub(FRAME, "[0.0, 0.0, 0.30]}", "[0.0, 0.0, 1.0e+308]}"),
        "steps[2].move.to.position",
        "within +-100.0 [m]",
        "      to: {position: [0.0, 0.0, 1.0e",
    ),
    (
        "exponent_without_dot",
        sub(FRAME, "[0.0, 0.0, 0.30]}", "[0.0, 0.0, 1e308]}"),
        "steps[2].move.to.position",
        "write 1.0e+308",
        "      to: {position: [0.0, 0.0, 1e308",
    ),
    (
        "payload_size_1e308",
        sub(FRAME, "size: [0.15, 0.15, 0.15]", "size: [1.0e+308, 0.1, 0.1]"),
        "environment.payloads[0].size",
        "within +-2.0 [m]",
        "    - {name: box",
    ),
    (
        "payload_size_negative",
        sub(FRAME, "size: [0.15, 0.15, 0.15]", "size: [-1, 0.15, 0.15]"),
        "environment.payloads[0].size",
        "must be > 0 [m]",
        "    - {name: box",
    ),
    (
        "anchor_1e6_m_away",
        sub(FRAME, WIRE0, "{winch: 0, anchor_position: [1.0e+6, 0, 1]}"),
        "wires[0].anchor_position",
        "within +-100.0 [m]",
        "  - {winch: 0, anchor_position",
    ),
    (
        "f_max_1e308",
        sub(OT, "control:\n", "control:\n  f_max: 1.0e+308\n"),
        "control.f_max",
        "must be <= 180.0 N",
        "  f_max:",
    ),
    (
        "gains_1e12",
        sub(OT, "control:\n", "control:\n  gains: {kp: 1.0e+12}\n"),
        "control.gains.kp",
        "must be <= 30000.0 N/m",
        "  gains:",
    ),
    (
        "backend_gazebo",
        sub(OT, "backend: sim", "backend: gazebo"),
        "backend",
        "unknown backend 'gazebo'; installed backends: sim",
        "backend: gazebo",
    ),
    (
        "backend_os_system",
        sub(OT, "backend: sim", "backend: 'os:system'"),
        "backend",
        "unknown backend 'os:system'",
        "backend: 'os:system'",
    ),
    (
        "ceiling_negative",
        sub(FLY, "ceiling: 2.6", "ceiling: -1"),
        "environment.ceiling",
        "must be at least the body's size",
        "  ceiling: -1",
    ),
    (
        "tag_id_twice",
        sub(FLY, "{id: 4, face", "{id: 0, face"),
        "environment.pillars[1].tags[0].id",
        "AprilTag id 0 is used twice",
        TAG_0_AGAIN,
    ),
    (
        "mavlink_port_99999",
        sub(FLY, "link: {type: sim}", "link: {type: mavlink, url: 'udpin:0.0.0.0:99999'}"),
        "drones[0].link.url",
        "must be a number in 1..65535",
        "    link: {type: mavlink",
    ),
    (
        "name_250_characters",
        sub(OT, "name: outdoor_trees", "name: " + "n" * 250),
        "name",
        "at most 64 characters",
        "name: nnn",
    ),
    (
        "pillar_section_zero",
        sub(FLY, "size: [0.35, 0.70]", "size: [0.0, 0.70]"),
        "environment.pillars[0].size",
        "must be > 0 [m]",
        "      size: [0.0, 0.70]",
    ),
    (
        "winch_null",
        sub(FLY, "{name: w_b, winch: 2,", "{name: w_b, winch: null,"),
        "wires[1].winch",
        "got nothing (null)",
        "  - {name: w_b, winch: null",
    ),
]

RAMP = "      ramp: 4.0\n      hold: 4.0\n"
MALFORMED += [
    (
        "expect_tolerance_without_position",
        sub(OT, RAMP, RAMP + "      expect: {lift_off: true, tolerance: 0.1}\n"),
        "steps[2].tension.expect.tolerance",
        "tolerance [m] needs a position",
        "      expect:",
    ),
    (
        "expect_unknown_key",
        sub(OT, RAMP, RAMP + "      expect: {lift: true}\n"),
        "steps[2].tension.expect.lift",
        "unknown key 'lift'",
        "      expect:",
    ),
]

# (id, mission text, message in the preflight report)
UNFLYABLE = [
    (
        "anchor_inside_body",
        sub(FRAME, WIRE0, "{winch: 0, anchor_position: [0.05, 0.05, 0.13]}"),
        "is inside the body",
    ),
    (
        "anchor_out_of_drum_reach",
        sub(FRAME, WIRE0, "{winch: 0, anchor_position: [9.0, 0.0, 1.0]}"),
        "more than the 5.3 m on its drum",
    ),
    ("start_below_ground", sub(OT, START_OT, "position: [0.0, -0.5, -5.0]"), "m under the ground"),
    (
        "start_inside_tree",
        sub(OT, START_OT, "position: [0.0, -1.4, 0.13]"),
        "inside the trunk of tree left_tree",
    ),
    (
        "trunk_through_cube",
        sub(FRAME, "  platforms:\n", POLE + "  platforms:\n"),
        "inside the trunk of tree pole",
    ),
    (
        "platform_overlaps_cube",
        sub(FRAME, "center: [0.0, 0.3, 0.45]", "center: [0.0, 0.1, 0.2]"),
        "overlaps the top of platform platform",
    ),
    (
        "payload_overlaps_cube",
        sub(FRAME, "position: [0.0, -0.22, 0.075]", "position: [0, -0.1, 0.075]"),
        "overlaps payload box",
    ),
    (
        "tension_before_attach",
        sub(OT, TIE + TAKE_UP, ""),
        "are not attached before this tension step",
    ),
    ("release_without_attach", sub(FRAME, HOOK, ""), "no payload is hooked"),
    (
        "attach_payload_twice",
        sub(FRAME, HOOK, HOOK + "  - attach_payload: {payload: box}\n"),
        "payload box is hooked already",
    ),
    (
        "attach_anchor_twice",
        sub(OT, TAKE_UP, "  - attach_anchor: {wires: [left_w]}\n" + TAKE_UP),
        "wire left_w is attached already",
    ),
    (
        "two_moves_in_parallel",
        sub(FRAME, LIFT, TWO_MOVES),
        "up_a, up_b would drive the body at the same time",
    ),
    (
        "max_duration_short",
        sub(OT, "seed: 0\n", "seed: 0\nmax_duration: 10\n"),
        "max_duration 10 s is shorter than the plan's own 35.5 s",
    ),
    (
        "timeout_short",
        sub(OT, "      ramp: 12.0\n", "      ramp: 12.0\n      timeout: 5\n"),
        "timeout 5 s is shorter than the step's own 17.0 s",
    ),
    (
        "drone_inside_pillar",
        sub(FLY, DRONE_A, "start: {position: [0.0, 1.4, 1.0], yaw_deg: 90}"),
        "drone d_a starts at (0.000, 1.400, 1.000) m, inside pillar pillar_a",
    ),
]


def check(tmp_path, capsys, text: str):
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with time_limit(10.0):
        code = main(["check", str(path)])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return path, code, out


@pytest.mark.parametrize(
    "label,text,field,message,marker", MALFORMED, ids=[c[0] for c in MALFORMED]
)
def test_malformed_mission_exits_2_at_the_fields_line(
    tmp_path, capsys, label, text, field, message, marker
):
    path, code, out = check(tmp_path, capsys, text)
    assert code == 2
    line = text[: text.index(marker)].count("\n") + 1
    assert f"{path}:{line}: {field}: " in out.err, (line, out.err)
    assert message in out.err, out.err
    if label == "winch_null":  # reported once, at the wire, not again at the drone
        assert "carries" not in out.err, out.err


@pytest.mark.parametrize("label,text,message", UNFLYABLE, ids=[c[0] for c in UNFLYABLE])
def test_unflyable_mission_exits_1_naming_why(tmp_path, capsys, label, text, message):
    _, code, out = check(tmp_path, capsys, text)
    assert code == 1
    assert "NOT flyable" in out.out and message in out.out, out.out


def test_a_number_without_a_range_of_its_own_is_still_bounded(tmp_path, capsys):
    # the robot's body mass states only "> 0": 1e308 kg would reach pinocchio
    from cubix_mission.robot import _shipped_path

    robot = _shipped_path("cubix").read_text().replace("  mass: 4.5", "  mass: 1.0e+308", 1)
    (tmp_path / "heavy.yaml").write_text(robot)
    path, code, out = check(tmp_path, capsys, sub(OT, "robot: cubix", "robot: heavy.yaml"))
    assert code == 2
    line = OT[: OT.index("robot: cubix")].count("\n") + 1
    assert f"{path}:{line}: robot: robot description 'heavy.yaml' is invalid" in out.err, out.err
    assert "heavy.yaml:" in out.err and "body.mass: must be <= 1e+09 kg" in out.err, out.err
