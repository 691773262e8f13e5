"""Apply :class:`cubix_mission.faults.FaultSpec` faults to a running :class:`SimWorld`.

The injector is a pre-step hook of the world: at each fault's time it changes
the physics or the sensors (never the controller), and it records a
``fault_injected`` event in ``world.events`` (and ``fault_cleared`` when a
timed fault ends) so tests can compare the executor's reaction time.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cubix_mission.faults import FaultSpec
from sim.wires import SimError

__all__ = ["FaultInjector"]


class FaultInjector:
    """Fires faults at their times.

    Args:
        world: the simulated world.
        faults: the faults to inject.
        winch_of: wire name -> winch index.
    """

    def __init__(self, world, faults: list[FaultSpec], winch_of: dict[str, int]) -> None:
        self.world = world
        self.pending = sorted(faults, key=lambda f: f.time)
        self.winch_of = winch_of
        self.active: list[tuple[float, FaultSpec, dict[str, Any]]] = []
        for f in self.pending:
            if f.kind in ("drone_link_loss", "tag_occlusion") and not hasattr(world, "drones"):
                raise SimError(f"fault {f.kind} needs drones, and this world has none")
        world.pre_step_hooks.append(self)

    def __call__(self, t: float) -> None:
        self.tick(t)

    def quiet_until(self, t: float) -> float:
        """Until when [s] (exclusive) the injector does nothing at a step: the next
        fault's start or an active fault's end (now while an anchor slides), so a
        compiled control cycle may run the steps before it without this hook."""
        horizon = self.pending[0].time if self.pending else math.inf
        for end, fault, _ in self.active:
            if fault.kind == "anchor_slip":
                return t
            horizon = min(horizon, end)
        return horizon

    def tick(self, t: float) -> None:
        while self.pending and self.pending[0].time <= t + 1e-12:
            self._start(self.pending.pop(0), t)
        for item in list(self.active):
            end, fault, state = item
            if fault.kind == "anchor_slip":
                self._slide(fault, state, t)
            if t >= end:
                self._stop(fault, state)
                self.active.remove(item)
                self.world.events.append({"t": t, "kind": "fault_cleared", "fault": fault.kind})

    # -- start / stop -------------------------------------------------------------------
    def _start(self, fault: FaultSpec, t: float) -> None:
        w, p = self.world, fault.params
        state: dict[str, Any] = {}
        duration = p.get("duration", math.inf)
        if fault.kind == "wire_break":
            winch = self.winch_of[p["wire"]]
            w.wires.broken[winch] = True
            w.wires._refresh()  # stop transmitting now, as break_overloaded does
            duration = 0.0
        elif fault.kind == "anchor_slip":
            winch = self.winch_of[p["wire"]]
            anchor = w.wires.anchors_in_world[winch].copy()
            toward = w.position - anchor
            state.update(
                winch=winch,
                start=anchor,
                t0=t,
                direction=toward / max(np.linalg.norm(toward), 1e-9),
            )
            duration = p["distance"] / max(p["speed"], 1e-9)
        elif fault.kind == "odometry_dropout":
            w.odometry.enabled = False
        elif fault.kind == "motor_saturation":
            winch = self.winch_of[p["wire"]]
            state["winch"] = winch
            w.winches.current_limit_scale[winch] = p["factor"]
            w.winches.refresh()
        elif fault.kind == "gust":
            w.external_wrench_in_world[:3] += p["force"]
        elif fault.kind == "model_mismatch":
            s = w.model_scale
            s.mass = p["mass"]
            s.winch_friction[:] = p["friction"]
            s.winch_efficiency[:] = p["efficiency"]
            if hasattr(w, "_update_mass_properties"):
                w._update_mass_properties()
            duration = 0.0
        else:  # drone faults: the drone side implements them
            handler = getattr(w, "inject_drone_fault", None)
            if handler is None:
                raise SimError(f"fault {fault.kind} is not supported by this world")
            handler(fault, t)
        w.events.append(
            {
                "t": t,
                "kind": "fault_injected",
                "fault": fault.kind,
                "params": {k: v for k, v in p.items() if k != "force"},
            }
        )
        if duration > 0:
            self.active.append((t + duration, fault, state))

    def _slide(self, fault: FaultSpec, state: dict[str, Any], t: float) -> None:
        p = fault.params
        s = min(p["distance"], p["speed"] * (t - state["t0"]))
        velocity = state["direction"] * (p["speed"] if s < p["distance"] else 0.0)
        self.world.move_anchor(state["winch"], state["start"] + state["direction"] * s, velocity)

    def _stop(self, fault: FaultSpec, state: dict[str, Any]) -> None:
        w, p = self.world, fault.params
        if fault.kind == "odometry_dropout":
            w.odometry.enabled = True
        elif fault.kind == "motor_saturation":
            w.winches.current_limit_scale[state["winch"]] = 1.0
            w.winches.refresh()
        elif fault.kind == "gust":
            w.external_wrench_in_world[:3] -= p["force"]
        elif fault.kind in ("drone_link_loss", "tag_occlusion"):
            handler = getattr(w, "clear_drone_fault", None)
            if handler is not None:
                handler(fault)
