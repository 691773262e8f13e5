"""The flying-anchor parts of missions: drones, deployed wires, drone steps, link factories."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cubix_mission.errors import ConfigError, MissionError
from cubix_mission.interfaces import RobotState, WinchMode
from cubix_mission.mission.context import RunContext
from cubix_mission.mission.drones import (
    create_drone_link,
    link_types,
    register_link_type,
    transform_camera_to_body,
)
from cubix_mission.mission.model import CameraSpec
from cubix_mission.mission.schema import load_mission
from drone.guidance import GuidanceConfig
from sim.drones import SimDroneConfig

ROOT = Path(__file__).resolve().parents[2]
GOOD = (ROOT / "missions" / "flying_anchors.yaml").read_text()


def variant(tmp_path, old: str, new: str) -> Path:
    assert old in GOOD, old
    path = tmp_path / "m.yaml"
    path.write_text(GOOD.replace(old, new, 1))
    return path


def test_shipped_mission_loads_with_drones_and_expected_anchors():
    m = load_mission(ROOT / "missions" / "flying_anchors.yaml")
    assert [d.name for d in m.drones] == ["d_a", "d_b"]
    d = m.drone("d_a")
    assert d.link == "sim" and d.carries == "w_a" and d.start_yaw == pytest.approx(math.pi / 2)
    # the camera the guidance needs (320 x 240, docs/apriltag.md), the default
    assert d.camera.scale == pytest.approx(1 / 3) and d.camera.rate_hz == 15.0
    assert isinstance(d.guidance, GuidanceConfig)
    # the wire from exit 0 (the cube yawed 45 deg) first touches the pillar's SE corner
    w = m.wire("w_a")
    assert w.pillar == "pillar_a"
    np.testing.assert_allclose(w.anchor_position, [0.175, 1.4 - 0.35, 1.7])
    np.testing.assert_allclose(m.wire("w_b").anchor_position, [-0.175, -1.4 + 0.35, 1.7])
    deploy = m.steps[0].children[0]
    assert deploy.kind == "deploy_anchor" and deploy.params["turns"] == 1.0
    assert deploy.params["crossing"] == pytest.approx(math.radians(40))


@pytest.mark.parametrize(
    ("old", "new", "field", "message"),
    [
        ("            drone: d_a\n", "            drone: d_x\n", "drone", "unknown drone 'd_x'"),
        (
            "            wire: w_a\n",
            "            wire: w_b\n",
            "drone",
            "wire w_b is carried by drone d_b, not d_a",
        ),
        (
            "            height: 1.7\n",
            "            height: 2.55\n",
            "height",
            "anchoring height 2.55 m is outside pillar pillar_a",
        ),
        ("            turns: 1\n", "            turns: 0.1\n", "turns", "must be >= 0.25"),
        (
            "    carries: w_a\n",
            "    carries: w_c\n",
            "carries",
            "carries 'w_c', which is not a wire deployed round a pillar",
        ),
        (
            "link: {type: sim}\n    start: {position: [0.5",
            "link: {type: radio}\n    start: {position: [0.5",
            "link.type",
            "must be one of sim, mavlink, tello",
        ),
        (
            "  - {name: w_a, winch: 0, anchor: pillar_a}",
            "  - {name: w_a, winch: 0, anchor: pillar_c}",
            "anchor",
            "unknown anchor 'pillar_c'",
        ),
    ],
)
def test_bad_drone_fields_are_reported_with_their_path(tmp_path, old, new, field, message):
    with pytest.raises(MissionError, match=message) as e:
        load_mission(variant(tmp_path, old, new))
    assert field in str(e.value)


def test_deployed_wires_need_a_drone_and_a_deploy_step(tmp_path):
    with pytest.raises(MissionError, match="wire w_a is deployed round a pillar but no drone"):
        load_mission(variant(tmp_path, "    carries: w_a\n", ""))
    text = GOOD.replace(
        "  - tension_up: {name: tension_up,",
        "  - attach_anchor: {wires: [w_a]}\n  - tension_up: {name: tension_up,",
    )
    path = tmp_path / "m2.yaml"
    path.write_text(text)
    with pytest.raises(MissionError, match="use deploy_anchor, not attach_anchor"):
        load_mission(path)


def test_camera_mount_matches_the_simulated_drone():
    """The mission's camera mount and the simulator's (independent code) agree."""
    spec = CameraSpec(position_in_body=(0.04, 0.01, -0.02), pitch=math.radians(12.0))
    sim = SimDroneConfig(camera_position_in_body=(0.04, 0.01, -0.02), camera_pitch=math.radians(12))
    np.testing.assert_allclose(transform_camera_to_body(spec), sim.transform_camera_to_body)


def test_link_factories_by_type():
    m = load_mission(ROOT / "missions" / "flying_anchors.yaml")
    spec = m.drone("d_a")
    with pytest.raises(ConfigError, match="link type 'sim' needs the simulator backend"):
        create_drone_link(spec, m, None)
    made = []
    register_link_type("test_fake", lambda s, mission, world: made.append(s.name) or "a link")
    assert "test_fake" in link_types()
    from dataclasses import replace

    assert create_drone_link(replace(spec, link="test_fake"), m, None) == "a link"
    assert made == ["d_a"]
    with pytest.raises(ConfigError, match="no link factory for type 'carrier_pigeon'"):
        create_drone_link(replace(spec, link="carrier_pigeon"), m, None)


class _Clock:
    def now(self) -> float:
        return 0.0

    def sleep_until(self, t: float) -> None:
        pass


def test_carried_wires_pay_out_until_they_are_anchored():
    m = load_mission(ROOT / "missions" / "flying_anchors.yaml")
    ctx = RunContext(m, backend=None, clock=_Clock(), site=None)
    n = m.robot.num_winches
    state = RobotState(
        0.0,
        np.zeros(3),
        np.array([0, 0, 0, 1.0]),
        np.zeros(3),
        np.zeros(3),
        np.ones(n),
        np.zeros(n),
        np.zeros(n),
    )
    cmd = ctx.command(state)  # braked, but the carried winches 0 and 2 pay out
    modes = [WinchMode(int(v)) for v in cmd.modes]
    assert modes[0] is WinchMode.PAYOUT and modes[2] is WinchMode.PAYOUT
    assert all(modes[k] is WinchMode.BRAKE for k in (1, 3, 4, 5, 6, 7))
    assert cmd.payout_tension == pytest.approx(0.15)
    ctx.attach(m.wire("w_a"))  # anchored: the controller has it (braked here)
    modes = [WinchMode(int(v)) for v in ctx.command(state).modes]
    assert modes[0] is WinchMode.BRAKE and modes[2] is WinchMode.PAYOUT
