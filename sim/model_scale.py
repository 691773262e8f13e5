"""Fault-injection factors on the simulated physics (:attr:`sim.world.SimWorld.model_scale`).

The world applies them at the start of every step, so a fault hook
(:attr:`sim.world.SimWorld.pre_step_hooks`) that changes one acts from that step on.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ModelScale"]


@dataclass
class ModelScale:
    """Fault-injection factors the world applies every step (1 = nominal).

    Attributes:
        mass: body mass and inertia factor.
        winch_friction: (m,) factor on each drum's Coulomb and viscous friction.
        winch_efficiency: (m,) factor on each drum's ``mu_p mu_G``.
        contact_friction: factor on the contact friction coefficient.
        wire_stiffness: factor on ``EA``.
    """

    num_winches: int
    mass: float = 1.0
    winch_friction: np.ndarray = field(default=None)  # type: ignore[assignment]
    winch_efficiency: np.ndarray = field(default=None)  # type: ignore[assignment]
    contact_friction: float = 1.0
    wire_stiffness: float = 1.0

    def __post_init__(self) -> None:
        if self.winch_friction is None:
            self.winch_friction = np.ones(self.num_winches)
        if self.winch_efficiency is None:
            self.winch_efficiency = np.ones(self.num_winches)
