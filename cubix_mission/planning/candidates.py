"""Candidate anchors a planner may tie wires to, from a mission's environment.

Every fixed anchor point is a candidate (frame corners and, with ``edges: true``,
edge midpoints; tree tie points; hooks and measured points). A tree's height
range becomes :data:`RANGE_LEVELS` candidates at evenly spaced heights on the
side of the trunk facing ``toward`` (or the task's centre); the chosen ones are
then refined continuously (:mod:`cubix_mission.planning.search`).

A pillar with ``anchor_heights`` and AprilTags (a drone can find it) gives
:func:`pillar_candidates`: its 4 vertical edges at the heights of
:func:`pillar_heights` (near a tag, so the drone sees one while it wraps).
A drone's wrap holds a wire at the edge the wire from the robot's exit point
first touches (:func:`cubix_mission.mission.drone_schema.expected_anchor`), so
an edge is a candidate only for the winches whose exit at the start pose sees
it that way for one of the two wrap directions (:func:`deploy_direction`);
their heights stay at the sampled levels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cubix_mission.environment import Environment

__all__ = [
    "Candidate",
    "candidates_of",
    "pillar_candidates",
    "pillar_heights",
    "TAG_REACH",
    "deploy_direction",
    "pillar_notes",
    "RANGE_LEVELS",
    "tree_point",
    "wound_length",
    "WRAP_CLEARANCE",
]

#: heights a range is sampled at before the continuous refinement
RANGE_LEVELS = 5
#: how far a wrap's height may be from a tag's on the pillar [m]: the camera
#: (+-21 deg vertically) keeps a 0.12 m tag in view at the wrap's 0.4 m
#: clearance; flying_anchors wraps 0.07 m below its tags, 0.37 m loses them
TAG_REACH = 0.075
#: the wrap a written ``deploy_anchor`` flies: full turns, crossing [deg] and the
#: flight's clearance from the pillar [m] (the step's defaults)
WRAP_TURNS, WRAP_CROSSING_DEG, WRAP_CLEARANCE = 1.0, 40.0, 0.4


def wound_length(pillar) -> float:
    """Wire wound round ``pillar`` by the written wrap [m] (as the preflight counts it)."""
    return 2.0 * float(np.sum(pillar.size)) * (WRAP_TURNS + WRAP_CROSSING_DEG / 360.0)


@dataclass(frozen=True)
class Candidate:
    """One place a wire may be tied.

    Attributes:
        name: the anchor name a wire would use (``frame.top_px_py``; for a range,
            ``<tree>.<range>`` plus the chosen height when written).
        position: [m, world].
        kind: ``corner``, ``edge``, ``tree``, ``hook``, ``measured`` or ``range``.
        owner: the tree a wire tied here touches (exempt from its trunk check), or None.
        range: for ``range`` candidates: (tree name, range name, low, high, toward xy).
        deploy: for ``pillar`` candidates (a drone wraps the wire): (pillar name,
            edge index, height [m]).
    """

    name: str
    position: np.ndarray
    kind: str
    owner: str | None = None
    range: tuple | None = None
    deploy: tuple | None = None


def tree_point(tree, height: float, toward_xy: np.ndarray) -> np.ndarray:
    """The point on ``tree``'s trunk surface facing ``toward_xy`` at ``height`` [m]."""
    d = np.asarray(toward_xy, float) - np.asarray(tree.position, float)
    n = np.linalg.norm(d)
    d = d / n if n > 1e-9 else np.array([1.0, 0.0])
    return np.array([*(np.asarray(tree.position) + tree.radius * d), height])


def candidates_of(env: Environment, centre_xy: np.ndarray, levels: int = RANGE_LEVELS):
    """All candidates of ``env``; ranges face ``centre_xy`` unless they say ``toward``."""
    out = []
    owners = {f"{t.name}.{a.name}": t.name for t in env.trees for a in t.anchors}
    for name, a in env.named_anchors().items():
        out.append(Candidate(name, np.asarray(a.position, float), a.kind, owners.get(name)))
    for tree in env.trees:
        for r in tree.anchor_ranges:
            toward = r.toward if r.toward is not None else centre_xy
            heights = [r.low] if r.high - r.low < 1e-6 else np.linspace(r.low, r.high, levels)
            for z in heights:
                out.append(
                    Candidate(
                        f"{tree.name}.{r.name}@{z:.3f}",
                        tree_point(tree, float(z), toward),
                        "range",
                        tree.name,
                        (tree.name, r.name, r.low, r.high, np.asarray(toward, float)),
                    )
                )
    return out


def _edges(pillar) -> np.ndarray:
    """(4, 2) xy of a pillar's vertical edges [m, world]."""
    hx, hy = 0.5 * np.asarray(pillar.size, float)
    signs = np.array([[1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]])
    return np.asarray(pillar.position, float) + signs * [hx, hy]


def pillar_heights(pillar, levels: int = RANGE_LEVELS) -> list[float]:
    """Heights a drone may wrap ``pillar`` at: its ``anchor_heights`` sampled at
    ``levels`` heights and at its tags' heights, keeping those within
    :data:`TAG_REACH` of a tag (the drone must see one while it wraps)."""
    low, high = pillar.anchor_range
    heights = {float(z) for z in np.linspace(low, high, levels)}
    heights |= {float(np.clip(t.height, low, high)) for t in pillar.tags}
    tags = np.array([t.height for t in pillar.tags], float)
    return sorted(z for z in heights if np.min(np.abs(tags - z)) <= TAG_REACH + 1e-9)


def pillar_candidates(env: Environment, levels: int = RANGE_LEVELS) -> list[Candidate]:
    """The edges of every pillar with ``anchor_heights`` and tags, at :func:`pillar_heights`."""
    out = []
    for p in env.pillars:
        if p.anchor_range is None or not p.tags:
            continue
        for z in pillar_heights(p, levels):
            for k, xy in enumerate(_edges(p)):
                out.append(
                    Candidate(
                        f"{p.name}#{k}@{z:.3f}",
                        np.array([xy[0], xy[1], float(z)]),
                        "pillar",
                        p.name,
                        deploy=(p.name, k, float(z)),
                    )
                )
    return out


def deploy_direction(pillar, exit_in_world: np.ndarray, corner: np.ndarray) -> int | None:
    """The wrap direction (1 ccw, -1 cw) whose anchor for a wire from ``exit_in_world``
    is ``corner`` [m, world], or None if neither wrap holds the wire there."""
    from cubix_mission.mission.drone_schema import expected_anchor

    for direction in (1, -1):
        anchor = expected_anchor(pillar, exit_in_world, float(corner[2]), direction)
        if np.linalg.norm(anchor - corner) < 1e-9:
            return direction
    return None


def pillar_notes(env: Environment, deployable: bool = True) -> list[str]:
    """What the planner leaves out of the pillars' candidates, and why."""
    out = []
    for p in env.pillars:
        if p.anchor_range is None:
            continue
        span = (
            f"pillar {p.name} offers anchor heights {p.anchor_range[0]:g}..{p.anchor_range[1]:g} m"
        )
        if not p.tags:
            out.append(f"{span} but has no AprilTags a drone could find: not planned")
        elif not pillar_heights(p):
            tags = ", ".join(sorted({f"{t.height:g}" for t in p.tags}))
            out.append(
                f"{span} but its tags are at {tags} m: a drone wrapping farther than "
                f"{TAG_REACH:g} m from them loses them; not planned"
            )
        elif not deployable:
            out.append(
                f"{span}: not planned, as the mission's own steps tie the wires (plan a "
                f"mission without attach_anchor / deploy_anchor steps to get drone-deployed wires)"
            )
    return out
