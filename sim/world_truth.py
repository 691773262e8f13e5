"""What a :class:`sim.world.SimWorld` reports: true pose, rates, encoders, ``truth()``.

:class:`WorldTruthMixin` holds the state-out part of the world's API (the ground
truth the ``/sim/truth`` topic records and the encoder readings the robot backend
sees). It keeps no state of its own: it reads the world's body state, the
velocity estimate ``_x_now``, wires, winches, payloads and drone fleet.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cubix_mission.spatial import quat_xyzw_from_matrix, transform_from
from sim.body import MassProperties
from sim.winches import DRUM_RADIUS_GROWTH, DRUM_SLIP, encoder_lengths_in_place

__all__ = ["WorldTruthMixin"]

Array = NDArray[np.float64]


#: a free box's quaternion by its yaw: a box (:class:`sim.contact.FreeBox`) is level and
#: keeps its yaw, so its rotation, and the quaternion ``truth()`` reports, is computed
#: once per box instead of at every record
_BOX_QUATS: dict[tuple[float, float], list[float]] = {}


def _box_quat(box: Any) -> list[float]:
    key = (box.yaw, math.copysign(1.0, box.yaw))  # -0.0 and 0.0 give other signs of zero
    quat = _BOX_QUATS.get(key)
    if quat is None:
        if len(_BOX_QUATS) > 1024:
            _BOX_QUATS.clear()
        quat = _BOX_QUATS[key] = quat_xyzw_from_matrix(box.rotation).tolist()
    return list(quat)


class WorldTruthMixin:
    """The state-out methods of :class:`sim.world.SimWorld` (a mixin of it)."""

    @property
    def transform_body_to_world(self) -> Array:
        """True body pose (4x4)."""
        return transform_from(self.rotation, self.position)

    @property
    def twist_in_world(self) -> Array:
        """True body twist ``[v; omega]`` at the current step [m/s, rad/s]."""
        return self._x_now[:6].copy()

    @property
    def paid_out_rates(self) -> Array:
        """True drum rates ``dL0/dt`` at the current step [m/s]."""
        return self._x_now[6:].copy()

    @property
    def mass_properties(self) -> MassProperties:
        """Mass properties of the body (with a hooked payload) as simulated."""
        return self._props

    def encoder_readings(self) -> tuple[Array, Array]:
        """Encoder paid-out lengths [m] and rates [m/s] (motor turns on the layered drum,
        :func:`sim.winches.encoder_lengths_in_place`)."""
        drum, params = self.winches.drum, self.winches.kernel_params
        if np.any(drum[DRUM_RADIUS_GROWTH]):
            paid = self.L0 + self.encoder_offsets
            previous = self._L0_previous + self.encoder_offsets + drum[DRUM_SLIP]
            encoder_lengths_in_place(paid, drum, params)
            encoder_lengths_in_place(previous, drum, params)
            return self.encoders.measure(paid, previous, self.dt)
        if self._fleet is not None and self._fleet.wraps:
            return self.encoders.measure(
                self.L0 + self.encoder_offsets,
                self._L0_previous + self.encoder_offsets + self.winches.drum[DRUM_SLIP],
                self.dt,
            )
        return self.encoders.measure(self.L0, self._L0_previous, self.dt)

    def truth(self) -> dict[str, Any]:
        """Ground truth of this step as JSON-ready plain data (the ``/sim/truth`` topic).

        Built at the log's state rate (100 Hz): whole arrays go to lists at once, and a
        hooked payload shares the body's rotation (its quaternion is the body's)."""
        wires, R, p = self.wires, self.rotation, self.position
        x = self._x_now.tolist()
        quat = quat_xyzw_from_matrix(R).tolist()
        payloads = {
            name: {
                "position_in_world": box.position.tolist(),
                "quat_xyzw": _box_quat(box),
                "hooked": False,
            }
            for name, box in self.payloads.items()
        }
        if self._hooked is not None:
            hook = R @ self._hooked.hook_offset_in_body + p
            payloads[self._hooked.name] = {
                "position_in_world": hook.tolist(),
                "quat_xyzw": quat,
                "hooked": True,
            }
        attached = wires.attached.tolist()
        anchors = wires.anchors_in_world.tolist()
        exits = wires.exit_points_in_world(R, p).tolist()
        return {
            "t": self._now,
            "position_in_world": p.tolist(),
            "quat_xyzw": quat,
            "linear_velocity_in_world": x[:3],
            "angular_velocity_in_world": x[3:6],
            "tensions": wires.tensions.tolist(),
            "unstretched_lengths": self.L0.tolist(),
            "paid_out_rates": x[6:],
            "winch_currents": self.winches.currents.tolist(),
            "winch_modes": self.winches.modes.tolist(),
            "attached": attached,
            "broken": wires.broken.tolist(),
            "anchors_in_world": [
                a if on else None for a, on in zip(anchors, attached, strict=True)
            ],
            "exit_points_in_world": exits,
            "contact_forces": self._integrator.contact_normal_forces.tolist(),
            "payloads": payloads,
            **self._drone_truth_fields(),
        }
