"""Payloads of a :class:`sim.world.SimWorld`: hooking, releasing, and their poses.

:class:`WorldPayloadsMixin` holds the payload part of the world's API. It keeps
no state of its own: it works on the world's ``payloads`` (name ->
:class:`sim.contact.FreeBox`, the free boxes), ``_hooked`` (the hooked
:class:`cubix_mission.environment.Payload`, or None), the body state and the
world's ``_update_mass_properties`` / ``_set_contact_points`` / ``_event``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cubix_mission.spatial import transform_from
from sim.body import compute_mass_matrix
from sim.contact import FreeBox, box_corners
from sim.wires import SimError

__all__ = ["WorldPayloadsMixin"]

Array = NDArray[np.float64]


class WorldPayloadsMixin:
    """The payload methods of :class:`sim.world.SimWorld` (a mixin of it)."""

    @property
    def hooked_payload(self) -> str | None:
        """Name of the hooked payload, if any."""
        return None if self._hooked is None else self._hooked.name

    def attach_payload(self, name: str, max_distance: float = 0.05) -> None:
        """Hook payload ``name``: its mass and inertia join the body.

        The box is rigidly attached at ``hook_offset_in_body`` (axes along the
        body's), its corners become contact points, and the joint motion keeps
        the total momentum (the box was at rest).

        Raises:
            SimError: unknown name, something already hooked, or the box farther
                than ``max_distance`` [m] from the hook point.
        """
        if self._hooked is not None:
            raise SimError(f"cannot hook {name!r}: {self._hooked.name!r} is already hooked")
        if name not in self.payloads:
            raise SimError(
                f"unknown payload {name!r}; free payloads: {sorted(self.payloads) or 'none'}"
            )
        payload = self.environment.payload(name)
        hook = self.rotation @ payload.hook_offset_in_body + self.position
        distance = float(np.linalg.norm(self.payloads[name].position - hook))
        if distance > max_distance:
            raise SimError(
                f"cannot hook {name!r}: the box centre is {distance:.3f} m from the hook point "
                f"(at most {max_distance} m); move the body over it first"
            )
        M_old = compute_mass_matrix(self._props, self.rotation)
        del self.payloads[name]
        self._hooked = payload
        self._update_mass_properties()
        self._set_contact_points(
            np.vstack([self._robot_corners, box_corners(payload.size, payload.hook_offset_in_body)])
        )
        M_new = compute_mass_matrix(self._props, self.rotation)
        for x in (self._x, self._x_now):
            x[:6] = np.linalg.solve(M_new, M_old @ x[:6])
        self._event(self._now, "payload_hooked", payload=name)

    def release_payload(self) -> str:
        """Let the hooked payload go; returns its name. It drops onto the surface below.

        Raises:
            SimError: nothing is hooked.
        """
        if self._hooked is None:
            raise SimError("release_payload: no payload is hooked")
        payload = self._hooked
        pose = self.transform_body_to_world @ transform_from(np.eye(3), payload.hook_offset_in_body)
        self.payloads[payload.name] = FreeBox.released(payload.name, payload.size, pose)
        self._hooked = None
        self._update_mass_properties()
        self._set_contact_points(self._robot_corners)
        self._event(self._now, "payload_released", payload=payload.name)
        return payload.name

    def payload_pose(self, name: str) -> Array:
        """``transform_payload_to_world`` (4x4) of a hooked or free payload.

        Raises:
            SimError: unknown payload.
        """
        if self._hooked is not None and self._hooked.name == name:
            return self.transform_body_to_world @ transform_from(
                np.eye(3), self._hooked.hook_offset_in_body
            )
        if name not in self.payloads:
            names = sorted([*self.payloads, *([self._hooked.name] if self._hooked else [])])
            raise SimError(f"unknown payload {name!r}; payloads: {names or 'none'}")
        box = self.payloads[name]
        return transform_from(box.rotation, box.position)
