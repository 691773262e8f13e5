"""SimWorld as a clock, its truth record, events, fault hooks and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cubix_mission.interfaces import Clock
from sim import SimWorld
from sim.body import GRAVITY
from sim.wires import SimError
from tests.sim.conftest import FRAME_CORNERS


def test_sleep_until_steps_exactly_as_needed(robot, empty_env):
    world = SimWorld(robot, empty_env)
    assert isinstance(world, Clock)
    assert world.now() == 0.0
    world.sleep_until(0.0105)  # between steps: 11 steps
    assert world._k == 11 and world.now() >= 0.0105
    world.sleep_until(0.1 + 0.2)  # 0.30000000000000004: float noise costs no extra step
    assert world._k == 300 and world.now() >= 0.1 + 0.2
    world.sleep_until(0.25)  # in the past: nothing
    assert world._k == 300
    world.step()
    assert world.now() == pytest.approx(0.301, abs=1e-12)
    t = 0.301
    for _ in range(50):  # an executor's loop: t += period
        t += 0.01
        world.sleep_until(t)
        assert world.now() >= t
    assert world._k == 801


def test_dt_and_substeps(robot, empty_env):
    """dt = 0.5 ms halves the step; free fall is exact either way."""
    for dt, substeps in ((0.0005, 1), (0.001, 4)):
        world = SimWorld(
            robot, empty_env, dt=dt, substeps=substeps, start_position=(0, 0, 5.0),
            aero_linear_damping=0.0, aero_angular_damping=0.0,
        )  # fmt: skip
        world.sleep_until(0.5)
        assert world.now() == pytest.approx(0.5)
        assert world.position[2] == pytest.approx(5.0 - 0.5 * GRAVITY * 0.25, rel=1e-12)


def test_truth_is_json_ready_and_complete(robot, empty_env):
    world = SimWorld(robot, empty_env, start_position=(0.0, 0.0, 0.5))
    world.attach_wire(0, FRAME_CORNERS[0])
    world.sleep_until(0.01)
    truth = json.loads(json.dumps(world.truth()))
    for key in (
        "t", "position_in_world", "quat_xyzw", "linear_velocity_in_world",
        "angular_velocity_in_world", "tensions", "unstretched_lengths", "paid_out_rates",
        "winch_currents", "winch_modes", "attached", "broken", "anchors_in_world",
        "exit_points_in_world", "contact_forces", "payloads",
    ):  # fmt: skip
        assert key in truth
    assert truth["t"] == pytest.approx(0.01)
    assert truth["anchors_in_world"][0] == FRAME_CORNERS[0].tolist()
    assert truth["anchors_in_world"][1] is None
    assert truth["attached"] == [True] + [False] * 7
    np.testing.assert_allclose(
        truth["exit_points_in_world"][0],
        world.rotation @ robot.exit_points_in_body[0] + world.position,
    )
    assert np.linalg.norm(truth["quat_xyzw"]) == pytest.approx(1.0)


def test_events_record_attach_and_detach(robot, empty_env):
    world = SimWorld(robot, empty_env, start_position=(0.0, 0.0, 0.5))
    world.attach_wire(2, FRAME_CORNERS[2], slack=0.05)
    world.sleep_until(0.002)
    world.detach_wire(2)
    kinds = [(e["kind"], e.get("winch"), e["t"]) for e in world.events]
    assert kinds[:2] == [("wire_attached", 2, 0.0), ("wire_detached", 2, 0.002)]
    assert world.truth()["tensions"][2] == 0.0


def test_mass_scale_fault_changes_the_hanging_tensions(robot, empty_env):
    """Scaling the true mass by 1.2 (fault hook) raises every tension of a 4-wire
    suspension by 20 % (statically determinate, up to the small geometry change)."""
    tensions = []
    for scale in (1.0, 1.2):
        world = SimWorld(robot, empty_env, start_position=(0.0, 0.0, 0.5),
                         aero_linear_damping=30.0, aero_angular_damping=3.0)  # fmt: skip
        world.model_scale.mass = scale
        for i in range(4):
            world.attach_wire(i, FRAME_CORNERS[i], slack=0.0)
        world.sleep_until(3.0)
        tensions.append(np.array(world.truth()["tensions"][:4]))
    np.testing.assert_allclose(tensions[1] / tensions[0], 1.2, rtol=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dt": 0.0}, "dt must be a positive number of seconds"),
        ({"substeps": 0}, "substeps must be an integer >= 1"),
        ({"start_position": (0.0, 1.0)}, "start_position must be 3 finite numbers"),
        ({"initial_payout": 6.0}, r"initial_payout 6\.0 m outside \[0, 5\.3\] m"),
    ],
)
def test_bad_configuration_is_rejected(robot, empty_env, kwargs, message):
    with pytest.raises(SimError, match=message):
        SimWorld(robot, empty_env, **kwargs)
