"""Simulator physics speed: one ``SimWorld.step()`` at dt = 1 ms with 8 wires.

``run(quick)`` returns one dict per measurement (benchmark protocol): step times
(median/p99 over single steps, odometry sampling every 5th step included), the
resulting steps per second and real-time factor, and the rigid-body forward
dynamics both ways (hand-written Newton-Euler, which the step uses, against
pinocchio's ABA with the frame conversions it needs).
Run alone with ``python -m benchmarks.bench_sim``.
"""

from __future__ import annotations

import numpy as np

from benchmarks.timing import row, time_calls
from cubix_mission.environment import Environment
from cubix_mission.interfaces import WinchMode
from cubix_mission.robot import load_robot
from sim import SimWorld
from sim.body import MassProperties, compute_acceleration

GOAL_STEPS = "goal >= 50,000 steps/s (50x real time at 1 ms); see note"
FRAME = np.array(
    [[sx * 0.5, sy * 0.5, z] for z in (1.0, 0.0) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
)


def _suspended(mode: WinchMode) -> SimWorld:
    world = SimWorld(load_robot("cubix"), Environment(), start_position=(0.05, -0.03, 0.5))
    for i in range(8):
        world.attach_wire(i, FRAME[i], slack=0.0 if i < 4 else -0.001)
    currents = np.full(8, 0.3) if mode == WinchMode.CURRENT else np.zeros(8)
    world.set_winch_command(currents, np.full(8, int(mode)), 2.0)
    world.sleep_until(0.1)
    return world


def _step_rows(name: str, world: SimWorld, n: int, note: str) -> list[dict]:
    samples = time_calls(lambda _i: world.step(), n, warmup=200)
    r = row(f"sim_step_{name}_us", samples, "< 20 us (50x real time)", note)
    mean_us = float(np.mean(samples))
    rate = 1e6 / mean_us
    return [
        r,
        {
            "name": f"sim_physics_steps_per_s_{name}",
            "value": rate,
            "unit": "steps/s",
            "goal": GOAL_STEPS,
            "note": f"real-time factor {rate * world.dt:.1f}x at dt = {world.dt * 1e3:g} ms "
            "(mean step, sensors included)",
        },
    ]


def _dynamics_rows(n: int) -> list[dict]:
    import pinocchio as pin

    robot = load_robot("cubix")
    props = MassProperties(robot.mass, robot.com_in_body, robot.inertia_about_com)
    rng = np.random.default_rng(0)
    R = pin.rpy.rpyToMatrix(*rng.normal(size=3) * 0.3)
    twist, wrench = rng.normal(size=6), rng.normal(size=6) * 10.0
    ne = time_calls(lambda _i: compute_acceleration(props, R, twist, wrench), n)

    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "body")
    model.appendBodyToJoint(
        joint,
        pin.Inertia(props.mass, props.com_in_body, props.inertia_about_com),
        pin.SE3.Identity(),
    )
    data = model.createData()
    q = np.concatenate([[0.0, 0.0, 0.5], pin.Quaternion(R).coeffs()])
    fext = pin.StdVec_Force()
    fext.append(pin.Force.Zero())
    fext.append(pin.Force.Zero())
    tau = np.zeros(6)

    def aba(_i):
        v_b, w_b = R.T @ twist[:3], R.T @ twist[3:]
        fext[1] = pin.Force(R.T @ wrench[:3], R.T @ wrench[3:])
        ddq = pin.aba(model, data, q, np.concatenate([v_b, w_b]), tau, fext)
        return np.concatenate([R @ (ddq[:3] + np.cross(w_b, v_b)), R @ ddq[3:]])

    pa = time_calls(aba, n)
    return [
        row("body_newton_euler_us", ne, "", "sim.body.compute_acceleration (6x6 solve)"),
        row("body_pinocchio_aba_us", pa, "", "pin.aba + local<->world conversions"),
    ]


def run(quick: bool = False) -> list[dict]:
    n = 2_000 if quick else 20_000
    note = "8 wires attached, 1 ms, Python/numpy"
    rows = []
    rows += _step_rows("8wires_braked", _suspended(WinchMode.BRAKE), n, note + ", all BRAKE")
    rows += _step_rows(
        "8wires_current", _suspended(WinchMode.CURRENT), n, note + ", all CURRENT (14-DoF solve)"
    )
    ground = SimWorld(load_robot("cubix"), Environment())
    ground.sleep_until(0.2)
    rows += _step_rows("on_ground", ground, n, "no wires, resting on 4 corners (contact)")
    rows += _dynamics_rows(n)
    return rows


if __name__ == "__main__":
    for r in run(quick=False):
        print(r)
