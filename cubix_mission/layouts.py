"""Wire layouts for known environments.

:func:`frame_8wire_layout` is the layout for the paper's first experiment (a
1 m x 1 m x 1 m frame, 8 wires "evenly distributed in all directions").

Why not the obvious one: tying each exit point to the frame corner in its own
octant makes every wire leave (nearly) radially, ``s_i`` parallel to ``r_i``,
so ``r_i x s_i ~ 0`` and ``W`` loses the rank of its moment rows (no torque
authority; DESIGN pitfall). The layout below was chosen by exhaustive search
over all 8! assignments of CubiX's 8 exit points to the 8 frame corners,
keeping only assignments where every wire leaves its relay edge outward (does
not cross the body) along the lift path, and maximising the worst capacity
margin (``cubix_mission.feasibility``) for gravity of the body plus a 1.0 kg
payload with a disturbance box of +-10 N and +-1 N m over a grid of 420 poses
of the lift workspace. The four upper exit points go down to the bottom corners
of their own quadrant; the four lower exit points go up to the top corners,
each turned a quarter turn about z (winch 4 at +x+y goes to the -x+y top
corner, and so on), so the upward wires wrap around the body like a helix and
give moment authority about z. Known limitation: with exit points on the
vertical edges, every wrench-closed assignment lets some wires touch each
other somewhere in the workspace (no interference-free assignment has a
positive margin); the simulator does not model wire-wire contact.
Measured margins are in ``docs/layouts.md`` and checked by
``tests/cubix_mission/test_layouts.py``.
"""

from __future__ import annotations

import numpy as np

from cubix_mission.kinematics import WireLayout

__all__ = ["FRAME_8WIRE_ASSIGNMENT", "frame_corners", "frame_8wire_layout"]

#: corner index (see :func:`frame_corners`) for winch 0..7
FRAME_8WIRE_ASSIGNMENT = (3, 2, 0, 1, 6, 7, 5, 4)


def frame_corners(size: float = 1.0, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The 8 corners of a cubic frame whose base is centred on ``origin`` [m].

    Index ``k = ix + 2 iy + 4 iz`` with ``ix, iy in {0: -size/2, 1: +size/2}`` and
    ``iz in {0: bottom, 1: top}``.
    """
    h = 0.5 * size
    o = np.asarray(origin, dtype=float)
    return np.array([[x, y, z] for z in (0.0, size) for y in (-h, h) for x in (-h, h)]) + o


def corner_name(k: int) -> str:
    """``"top_px_ny"``-style name of corner ``k``."""
    ix, iy, iz = k & 1, (k >> 1) & 1, (k >> 2) & 1
    return f"{'top' if iz else 'bottom'}_{'px' if ix else 'nx'}_{'py' if iy else 'ny'}"


def frame_8wire_layout(size: float = 1.0, origin=(0.0, 0.0, 0.0)) -> WireLayout:
    """The wrench-closed 8-wire layout of the 1 m frame experiment."""
    corners = frame_corners(size, origin)
    anchors = corners[list(FRAME_8WIRE_ASSIGNMENT)]
    return WireLayout(tuple(range(8)), anchors, tuple(f"w{i}" for i in range(8)))
