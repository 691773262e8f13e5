"""Anchor self-calibration: true anchor positions and wire length offsets from samples.

At each of several static poses ``k`` the robot records its odometry pose
``(p_k, R_k)``, the encoder length ``e_ik`` of every wire ``i`` and, when known,
its tension ``f_ik``. With exit point ``b_i`` (body), anchor ``a_i`` (world) and
the wire's axial stiffness ``EA``, an intact taut wire reads

.. math::

    e_{ik} = \\frac{|a_i - p_k - R_k b_i|}{1 + f_{ik} / EA} + \\delta_i

(the free length is the stretched geometric length over ``1 + f/EA``;
``delta_i`` is the encoder length minus the free length, the
:attr:`~cubix_mission.mission.context.RunContext.length_offsets` convention).
Each wire has its own unknowns ``x_i = (a_i, delta_i)`` (or ``a_i`` alone when
its offset is known), so :func:`estimate_anchors` solves one small nonlinear
least-squares problem per wire (``scipy.optimize.least_squares``, ``soft_l1``
loss so a bad sample does not drag the fit), then reports per wire:

- the residuals (RMS and largest) at the solution;
- the covariance ``sigma^2 (J^T J)^-1``, ``J`` the residuals' Jacobian at the
  solution and ``sigma`` the residuals' robust spread (never below the
  ``noise_floor``: a perfect fit of few samples does not prove a small error);
- an observability check on ``J``: its singular values. A wire whose poses do
  not determine its unknowns (rank below the number of unknowns, or a worst
  1-sigma direction above its tolerance) is refused with the direction the poses
  cannot see. The tolerance is ``max_uncertainty`` or, for a far anchor, the
  angle ``max_angle`` seen from the body, whichever is larger: an anchor error
  ``d`` across a wire of length ``L`` turns the wire by ``d / L`` and changes its
  length over a move ``s`` by about ``d s / L``, so what a far anchor may be off
  by grows with ``L``. At the default 1 deg a 0.5 m move shifts a wire's predicted
  length by about 9 mm per sigma (the wire-length monitor allows 5 cm) and its
  tension direction by 1 deg (1.7 % of the tension sideways).

Small excitations determine an anchor's position across the wire well and its
distance along the wire together with the offset only weakly (both change the
length alike, apart from the sphere's curvature): estimate the offsets only
when the poses span enough angle, or give them (``offsets``) and fit anchors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cubix_mission.errors import CubixError

__all__ = [
    "CalibrationError",
    "UnobservableAnchor",
    "WireCalibration",
    "Calibration",
    "estimate_anchors",
    "predicted_lengths",
]

#: smallest singular value, relative to the largest, of a determined fit
RANK_TOLERANCE = 1e-8


class CalibrationError(CubixError):
    """The samples cannot be used (shapes, values) or the estimate is refused."""


class UnobservableAnchor(CalibrationError):
    """The poses do not determine one or more anchors (``wires`` names them)."""

    def __init__(
        self, message: str, wires: Sequence[str], calibration: Calibration | None = None
    ) -> None:
        super().__init__(message)
        self.wires = tuple(wires)
        #: every wire's fit, the refused ones included (for the log)
        self.calibration = calibration


@dataclass(frozen=True)
class WireCalibration:
    """One wire's estimate.

    Attributes:
        name: the wire.
        anchor: estimated anchor [m, world].
        anchor_nominal: the anchor the fit started from [m, world].
        offset: encoder length minus free length [m] (given or estimated).
        offset_estimated: whether ``offset`` was estimated.
        anchor_sigma: 1-sigma uncertainty per world axis [m].
        anchor_sigma_max: 1-sigma along the worst direction [m].
        offset_sigma: 1-sigma of the offset [m] (0 when given).
        covariance: covariance of the unknowns (anchor, then offset) [m^2].
        residual_rms, residual_max: encoder residuals at the solution [m].
        singular_values: of the Jacobian, largest first [-].
        rank: the Jacobian's numerical rank.
    """

    name: str
    anchor: np.ndarray
    anchor_nominal: np.ndarray
    offset: float
    offset_estimated: bool
    anchor_sigma: np.ndarray
    anchor_sigma_max: float
    offset_sigma: float
    covariance: np.ndarray
    residual_rms: float
    residual_max: float
    singular_values: np.ndarray
    rank: int

    @property
    def correction(self) -> np.ndarray:
        """Estimated minus nominal anchor [m]."""
        return self.anchor - self.anchor_nominal


@dataclass(frozen=True)
class Calibration:
    """The estimate of every wire (in the order given) and the samples' count."""

    wires: tuple[WireCalibration, ...]
    num_poses: int

    def wire(self, name: str) -> WireCalibration:
        for w in self.wires:
            if w.name == name:
                return w
        raise KeyError(name)

    @property
    def residual_rms(self) -> float:
        """RMS of every wire's residuals [m]."""
        return float(np.sqrt(np.mean([w.residual_rms**2 for w in self.wires])))


def predicted_lengths(
    anchor: np.ndarray,
    offset: float,
    exit_in_body: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    stretch: np.ndarray,
) -> np.ndarray:
    """Encoder lengths (N,) [m] of one wire at N poses (module docstring's equation);
    ``stretch`` (N,) is ``1 + f/EA``."""
    exits = np.einsum("kij,j->ki", rotations, exit_in_body) + positions
    return np.linalg.norm(anchor - exits, axis=1) / stretch + offset


def _jacobian(anchor, exit_in_body, positions, rotations, stretch, with_offset) -> np.ndarray:
    exits = np.einsum("kij,j->ki", rotations, exit_in_body) + positions
    d = anchor - exits
    g = np.linalg.norm(d, axis=1)
    J = d / (g * stretch)[:, None]
    if with_offset:
        J = np.hstack([J, np.ones((len(g), 1))])
    return J


def _check_inputs(exits, anchors, positions, rotations, lengths, tensions, EA, names):
    exits = np.asarray(exits, dtype=float)
    anchors = np.asarray(anchors, dtype=float)
    positions = np.asarray(positions, dtype=float)
    rotations = np.asarray(rotations, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    if exits.ndim != 2 or exits.shape[1] != 3:
        raise CalibrationError(f"exit points must be (m, 3), got shape {exits.shape}")
    m = exits.shape[0]
    if m == 0:
        raise CalibrationError("no wires to calibrate: give at least one exit point and anchor")
    if anchors.shape != (m, 3):
        raise CalibrationError(
            f"nominal anchors must be ({m}, 3) like the exits, got {anchors.shape}"
        )
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise CalibrationError(f"positions must be (N, 3), got shape {positions.shape}")
    n = positions.shape[0]
    if rotations.shape != (n, 3, 3):
        raise CalibrationError(f"rotations must be ({n}, 3, 3), got shape {rotations.shape}")
    if lengths.shape != (n, m):
        raise CalibrationError(f"lengths must be (poses, wires) = ({n}, {m}), got {lengths.shape}")
    for label, arr in (("positions", positions), ("rotations", rotations), ("lengths", lengths)):
        if not np.all(np.isfinite(arr)):
            raise CalibrationError(f"{label} contain NaN or inf: drop those samples first")
    orth = np.abs(np.einsum("kji,kjl->kil", rotations, rotations) - np.eye(3)).max(initial=0.0)
    if orth > 1e-6:
        raise CalibrationError(f"rotations must be rotation matrices (|R^T R - I| = {orth:.2g})")
    if np.any(lengths <= 0.0):
        raise CalibrationError("encoder lengths must be > 0 m (a wire on its drum is not taut)")
    if tensions is None:
        stretch = np.ones((n, m))
    else:
        if EA is None or not EA > 0.0:
            raise CalibrationError(f"tensions need the wire's axial stiffness EA > 0 N, got {EA}")
        tensions = np.asarray(tensions, dtype=float)
        if tensions.shape != (n, m) or not np.all(np.isfinite(tensions)):
            raise CalibrationError(f"tensions must be finite, ({n}, {m}), got {tensions.shape}")
        if np.any(tensions < 0.0):
            raise CalibrationError("tensions must be >= 0 N (a wire does not push)")
        stretch = 1.0 + tensions / EA
    names = tuple(names) if names is not None else tuple(f"w{i}" for i in range(m))
    if len(names) != m:
        raise CalibrationError(f"{len(names)} names for {m} wires")
    return exits, anchors, positions, rotations, lengths, stretch, names


def estimate_anchors(
    exit_points_in_body: ArrayLike,
    anchors_nominal: ArrayLike,
    positions: ArrayLike,
    rotations: ArrayLike,
    lengths: ArrayLike,
    *,
    tensions: ArrayLike | None = None,
    axial_stiffness: float | None = None,
    offsets: Sequence[float | None] | None = None,
    names: Sequence[str] | None = None,
    noise_floor: float = 2e-4,
    max_uncertainty: float = 0.01,
    max_angle: float = np.radians(1.0),
) -> Calibration:
    """Fit each wire's anchor (and length offset) to the samples (module docstring).

    Args:
        exit_points_in_body: (m, 3) the wires' exit points [m, body].
        anchors_nominal: (m, 3) the anchors the fit starts from [m, world].
        positions: (N, 3) body positions at the static poses [m, world].
        rotations: (N, 3, 3) body orientations (body -> world).
        lengths: (N, m) encoder lengths [m].
        tensions: (N, m) wire tensions [N] for the stretch ``f/EA``, or None (none).
        axial_stiffness: the wire's EA [N] (needed with ``tensions``).
        offsets: per wire, a known offset [m] or None to estimate it; None: estimate all.
        names: wire names for the report.
        noise_floor: the least residual standard deviation taken for the
            uncertainty [m] (the encoder's and odometry's resolution).
        max_uncertainty: a wire whose worst 1-sigma anchor direction exceeds this, and
            ``max_angle`` times the wire's length, is refused as not determined by the
            poses [m].
        max_angle: that 1-sigma over the wire's median length may reach this [rad]
            (0: ``max_uncertainty`` alone).

    Raises:
        CalibrationError: bad shapes or values, or a fit that failed.
        UnobservableAnchor: the poses do not determine some anchors (every one is named,
            with the direction the poses do not see).
    """
    exits, anchors, P, R, E, S, names = _check_inputs(
        exit_points_in_body, anchors_nominal, positions, rotations, lengths, tensions,
        axial_stiffness, names,
    )  # fmt: skip
    m, n = exits.shape[0], P.shape[0]
    if offsets is None:
        offsets = [None] * m
    if len(offsets) != m:
        raise CalibrationError(f"{len(offsets)} offsets for {m} wires (None: estimate)")
    if not noise_floor > 0.0 or not max_uncertainty > 0.0:
        raise CalibrationError("noise_floor and max_uncertainty must be > 0 m")
    if not 0.0 <= max_angle < np.pi / 2:
        raise CalibrationError(f"max_angle {max_angle!r} rad is not in [0, pi/2)")
    out, refused = [], []
    for i in range(m):
        known = offsets[i]
        w, problem = _fit_wire(
            names[i], exits[i], anchors[i], P, R, E[:, i], S[:, i], known, noise_floor,
            max_uncertainty, max_angle,
        )  # fmt: skip
        out.append(w)
        if problem:
            refused.append((names[i], problem))
    if refused:
        text = "; ".join(f"{name}: {why}" for name, why in refused)
        raise UnobservableAnchor(
            f"the {n} poses do not determine {len(refused)} anchor(s): {text}",
            [name for name, _ in refused],
            Calibration(tuple(out), n),
        )
    return Calibration(tuple(out), n)


def _fit_wire(name, exit_b, anchor0, P, R, e, stretch, known, noise_floor, max_unc, max_angle):
    with_offset = known is None
    k = 4 if with_offset else 3
    n = len(e)
    if with_offset:
        delta0 = float(np.median(e - predicted_lengths(anchor0, 0.0, exit_b, P, R, stretch)))
        x0 = np.append(anchor0, delta0)
    else:
        x0 = anchor0.copy()

    def split(x):
        return x[:3], (x[3] if with_offset else float(known))

    def fun(x):
        a, d = split(x)
        return predicted_lengths(a, d, exit_b, P, R, stretch) - e

    def jac(x):
        return _jacobian(split(x)[0], exit_b, P, R, stretch, with_offset)

    # scipy.optimize costs about half a second to import: only a run that calibrates pays it
    from scipy.optimize import least_squares

    try:
        sol = least_squares(fun, x0, jac=jac, loss="soft_l1", f_scale=3.0 * noise_floor)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise CalibrationError(f"wire {name}: the fit failed: {exc}") from exc
    a, d = split(sol.x)
    r = fun(sol.x)
    J = jac(sol.x)
    sv = np.linalg.svd(J, compute_uv=False)
    rank = int(np.sum(sv > RANK_TOLERANCE * sv[0]))
    dof = n - k
    # the residuals' spread, robust (1.4826 MAD, as the loss is): one bad sample the
    # loss discounts does not inflate every uncertainty
    spread = 1.4826 * float(np.median(np.abs(r))) * np.sqrt(n / dof) if dof > 0 else 0.0
    sigma = max(noise_floor, spread)
    problem = None
    if n < k:
        problem = f"{n} poses for {k} unknowns (anchor{' and offset' if with_offset else ''})"
    if rank < k:
        cov = np.full((k, k), np.inf)
        _, _, Vt = np.linalg.svd(J)
        problem = problem or (
            f"the Jacobian has rank {rank} of {k} (the poses see no change along "
            f"{_direction(Vt[-1], with_offset)}); move through poses that turn this wire"
        )
    else:
        JtJ_inv = np.linalg.inv(J.T @ J)
        cov = sigma**2 * JtJ_inv
    pos_cov = cov[:3, :3]
    if np.all(np.isfinite(pos_cov)):
        eig, vec = np.linalg.eigh(pos_cov)
        worst = float(np.sqrt(max(eig[-1], 0.0)))
        length = float(np.median(predicted_lengths(a, 0.0, exit_b, P, R, 1.0)))
        tolerance = max(max_unc, np.tan(max_angle) * length)
        if problem is None and worst > tolerance:
            far = (
                f" ({np.degrees(max_angle):.2f} deg at its {length:.2f} m)"
                if tolerance > max_unc
                else ""
            )
            problem = (
                f"1-sigma {worst * 1000:.1f} mm along {_fmt(vec[:, -1])} exceeds "
                f"{tolerance * 1000:.1f} mm{far} (condition {sv[0] / sv[-1]:.3g}): the poses "
                "barely change this wire's length along that direction; use larger pose "
                "offsets" + (" or give the length offset" if with_offset else "")
            )
        sig = np.sqrt(np.clip(np.diag(pos_cov), 0.0, None))
    else:
        worst, sig = float("inf"), np.full(3, np.inf)
    w = WireCalibration(
        name=name,
        anchor=np.asarray(a, dtype=float).copy(),
        anchor_nominal=anchor0.copy(),
        offset=float(d),
        offset_estimated=with_offset,
        anchor_sigma=sig,
        anchor_sigma_max=worst,
        offset_sigma=float(np.sqrt(cov[3, 3])) if with_offset else 0.0,
        covariance=cov,
        residual_rms=float(np.sqrt(np.mean(r**2))),
        residual_max=float(np.max(np.abs(r))),
        singular_values=sv,
        rank=rank,
    )
    return w, problem


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:+.2f}" for x in v) + ")"


def _direction(v, with_offset) -> str:
    text = f"anchor direction {_fmt(v[:3] / max(np.linalg.norm(v[:3]), 1e-12))}"
    if with_offset and abs(v[3]) > 1e-3:
        text += f" traded against the length offset ({v[3]:+.2f})"
    return text
