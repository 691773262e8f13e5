"""The compiled control cycle (sim.control_cycle) against the executor's Python ticks:
the same kernels in the same order, so the same run to the last bit: trajectories,
step records, faults and their detection times, with and without injected faults,
and whatever the size of the compiled calls (10 ticks per call or 1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from cubix_mission.backends import backend_for_mission
from cubix_mission.faults import parse_inject
from cubix_mission.mission.cycle import DONE
from cubix_mission.mission.executor import Executor
from cubix_mission.mission.schema import load_mission

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "missions"


class Counting:
    """The simulator backend, counting the ticks its compiled cycles ran; with
    ``one_tick`` the cycles run one tick per compiled call (N = 1)."""

    def __init__(self, backend, one_tick: bool) -> None:
        self.backend = backend
        self.one_tick = one_tick
        self.compiled_ticks = 0

    def __getattr__(self, name):
        return getattr(self.backend, name)

    def run_control_ticks(self, program, n):
        done, state, code, kernel_code = 0, None, DONE, 0
        while done < n:
            ticks, code, kernel_code, s = self.backend.run_control_ticks(
                program, 1 if self.one_tick else n - done
            )
            done += ticks
            state = s or state
            if code != DONE or ticks == 0 or not self.one_tick:
                break
        self.compiled_ticks += done
        return done, code, kernel_code, state


def run(path: Path, how: str, inject: tuple[str, ...] = (), pacing: float = 0.0):
    """Run a mission with compiled cycles of 10 ticks (``"batched"``), of 1 tick
    (``"single"``) or Python ticks only (``"python"``); the body's true state after
    every mission tick, the result and the world's events."""
    mission = load_mission(path)
    wires = [w.name for w in mission.wires]
    faults = [parse_inject(text, wires, []) for text in inject]
    backend, world = backend_for_mission(mission, name="sim", faults=faults)
    world.real_time_pacing = pacing
    counting = None
    if how != "python":
        backend = counting = Counting(backend, one_tick=how == "single")
    trajectory = []

    class Recorder:
        def tick(self, ctx, cmd):
            fleet = world._fleet  # the drones, where a mission flies them
            drones = [d.position_in_world for d in fleet.drones.values()] if fleet else []
            trajectory.append(
                np.concatenate(
                    [[world.now()], world.position, world.rotation.ravel(), world.L0, *drones]
                )
            )

        def step_event(self, *args):
            pass

    executor = Executor(
        mission, backend, world, site=world, telemetry=Recorder(), compiled_cycles=how != "python"
    )
    result = executor.run()
    return np.array(trajectory), result, world.events, counting


def assert_same(a, b):
    (ta, ra, ea, _), (tb, rb, eb, _) = a, b
    assert ra.outcome == rb.outcome and ra.message == rb.message
    assert [(r["name"], r["status"], r["t_end"]) for r in ra.steps] == [
        (r["name"], r["status"], r["t_end"]) for r in rb.steps
    ]
    assert [(f.kind, f.t) for f in ra.faults] == [(f.kind, f.t) for f in rb.faults]
    # the first difference only (a diff of whole event lists takes pytest a minute)
    first = next((k for k, (a, b) in enumerate(zip(ea, eb, strict=False)) if a != b), None)
    assert first is None and len(ea) == len(eb), (first, len(ea), len(eb))
    assert ta.shape == tb.shape
    diff = float(np.max(np.abs(ta - tb)))
    assert diff <= 1e-9


@pytest.mark.parametrize("name", ["outdoor_trees", "frame_8wire"])
def test_compiled_cycles_reproduce_the_python_ticks(name):
    path = MISSIONS / f"{name}.yaml"
    batched, python = run(path, "batched"), run(path, "python")
    assert batched[1].outcome.value == "succeeded"
    # (nearly) every tick ran compiled
    ticks = round(batched[1].duration * 1000)
    assert batched[3].compiled_ticks > 0.95 * ticks
    assert_same(batched, python)


def test_drone_steps_between_compiled_batches_give_the_python_run(tmp_path):
    """With drones the batches end at each drone step (10 ms), whose wire wraps, drone
    dynamics and contacts step in Python: the first 8 s of a deploy (takeoff, the
    carried wire paying out behind the drone) are the Python ticks' to the bit."""
    doc = yaml.safe_load((MISSIONS / "flying_anchors.yaml").read_text())
    for key in ("wires", "drones"):
        doc[key] = doc[key][:1]
    doc["environment"]["pillars"] = doc["environment"]["pillars"][:1]
    deploy = doc["steps"][0]["parallel"]["steps"][0]["deploy_anchor"]
    deploy.pop("retries")
    deploy.update(timeout=8.0, on_failure="abort")  # ends the run in the approach
    doc["steps"] = [{"deploy_anchor": deploy}]
    path = tmp_path / "deploy.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    batched, python = run(path, "batched"), run(path, "python")
    assert batched[1].outcome.value == "failed" and "timed out" in batched[1].message
    assert batched[3].compiled_ticks > 0.95 * round(batched[1].duration * 1000)
    trajectory = batched[0]  # t, body position, rotation, free lengths, drone position
    climbed = trajectory[:, -1].max() - trajectory[0, -1]
    paid_out = trajectory[:, 13].max() - trajectory[0, 13]  # its wire, on winch 0
    assert climbed > 0.5 and paid_out > 0.1
    assert_same(batched, python)


def hover(tmp_path: Path) -> Path:
    text = (MISSIONS / "frame_8wire.yaml").read_text()
    text = text.split("  - move:\n      name: over_the_box")[0]
    path = tmp_path / "frame_hover.yaml"
    path.write_text(text + "  - hold: {name: hover, duration: 3.0}\n")
    return path


FAULTS = [
    "wire_break@2.5:wire=w5",
    "anchor_slip@2.5:wire=w5",
    "odometry_dropout@2.5:duration=1",
    "motor_saturation@2.5:wire=w5,factor=0.05",
    "gust@2.5:force=400/0/0",
    "model_mismatch@2.5:mass=3.0",
]


@pytest.mark.parametrize("inject", FAULTS, ids=[f.split("@")[0] for f in FAULTS])
def test_each_fault_is_detected_on_the_same_tick(tmp_path, inject):
    path = hover(tmp_path)
    batched, python = run(path, "batched", (inject,)), run(path, "python", (inject,))
    assert batched[1].outcome.value == "failed"  # the failsafe fired
    assert_same(batched, python)
    assert batched[3].compiled_ticks > 1000  # it ran compiled up to and after the fault


@pytest.mark.parametrize("inject", FAULTS[::2], ids=[f.split("@")[0] for f in FAULTS[::2]])
def test_one_tick_calls_give_the_same_run(tmp_path, inject):
    path = hover(tmp_path)
    single, python = run(path, "single", (inject,)), run(path, "python", (inject,))
    assert_same(single, python)
    assert single[3].compiled_ticks > 1000


def test_a_paced_world_runs_compiled_and_keeps_to_the_wall_clock(tmp_path):
    """Pacing (protocol links, --realtime, a pause) waits after each compiled batch: the
    run is the unpaced one to the bit, (nearly) every tick compiled, and it takes at
    least its simulated time divided by the pacing factor on the wall clock."""
    import time

    path, factor = hover(tmp_path), 4.0
    start = time.monotonic()
    paced = run(path, "batched", pacing=factor)
    wall = time.monotonic() - start
    assert paced[1].outcome.value == "succeeded"
    assert paced[3].compiled_ticks > 0.95 * round(paced[1].duration * 1000)
    from sim.world import PACE_SLACK

    assert wall >= paced[1].duration / factor - PACE_SLACK  # it sleeps once 20 ms ahead
    assert_same(paced, run(path, "batched"))
