"""Anchor calibration (cubix_mission.calibration) on synthetic samples.

The samples come from the kinematics (:func:`cubix_mission.kinematics.wire_lengths`,
an independent computation of the exit-to-anchor distances) with the stretch
``f/EA`` and seeded noise; the fit must find the true anchors within its own
reported uncertainty and refuse what the poses cannot determine.
"""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.calibration import (
    CalibrationError,
    UnobservableAnchor,
    estimate_anchors,
)
from cubix_mission.kinematics import wire_lengths
from cubix_mission.robot import load_robot
from cubix_mission.spatial import matrix_from_rpy

ROBOT = load_robot("cubix")
EXITS = ROBOT.exit_points_in_body
EA = ROBOT.wire.axial_stiffness
#: the 1 m frame's corners in frame_8wire's winch order
NOMINAL = np.array(
    [[0.5, 0.5, 0], [-0.5, 0.5, 0], [-0.5, -0.5, 0], [0.5, -0.5, 0],
     [-0.5, 0.5, 1], [0.5, 0.5, 1], [0.5, -0.5, 1], [-0.5, -0.5, 1]], dtype=float,
)  # fmt: skip
CENTRE = np.array([0.0, 0.0, 0.3])


def excitation(step=0.03, angle_deg=5.0):
    """The centre and +-step along each axis, +-angle about each axis."""
    poses = [(np.zeros(3), np.zeros(3))]
    for ax in range(3):
        for s in (-1.0, 1.0):
            d, r = np.zeros(3), np.zeros(3)
            d[ax], r[ax] = step * s, np.radians(angle_deg) * s
            poses += [(d, np.zeros(3)), (np.zeros(3), r)]
    P = np.array([CENTRE + d for d, _ in poses])
    R = np.array([matrix_from_rpy(r) for _, r in poses])
    return P, R


def samples(true, P, R, tensions, offsets, noise, rng, exits=EXITS):
    lengths = []
    for p, Rk, f in zip(P, R, tensions, strict=True):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = Rk, p
        lengths.append(wire_lengths(T, exits, true) / (1.0 + f / EA) + offsets)
    return np.array(lengths) + rng.normal(size=(len(P), len(true))) * noise


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_offset_anchors_within_the_reported_uncertainty(seed):
    rng = np.random.default_rng(seed)
    true = NOMINAL + rng.normal(size=NOMINAL.shape) * 0.03  # ~5 cm off
    P, R = excitation()
    f = rng.uniform(10.0, 60.0, size=(len(P), 8))
    E = samples(true, P, R, f, np.zeros(8), 1e-4, rng)
    cal = estimate_anchors(
        EXITS, NOMINAL, P, R, E, tensions=f, axial_stiffness=EA, offsets=[0.0] * 8,
        noise_floor=1e-4,
    )  # fmt: skip
    for w, a in zip(cal.wires, true, strict=True):
        err = w.anchor - a
        # Mahalanobis distance of the error (3 dof): 99.9 % of draws below 16.3
        d2 = float(err @ np.linalg.solve(w.covariance, err))
        assert d2 < 16.3, (w.name, err, w.anchor_sigma)
        assert w.anchor_sigma_max < 0.005
        assert np.linalg.norm(err) < 0.01
        assert w.rank == 3
    # the residuals are the noise (0.1 mm), not the 5 cm the nominal anchors are off
    assert 0.5e-4 < cal.residual_rms < 1.5e-4


def test_anchor_and_offset_together_from_large_poses():
    rng = np.random.default_rng(3)
    true = NOMINAL + rng.normal(size=NOMINAL.shape) * 0.03
    offsets = rng.uniform(-0.05, 0.05, size=8)
    P, R = excitation(step=0.15, angle_deg=20.0)
    E = samples(true, P, R, np.zeros((len(P), 8)), offsets, 5e-5, rng)
    cal = estimate_anchors(EXITS, NOMINAL, P, R, E, noise_floor=5e-5, max_uncertainty=0.02)
    for w, a, d in zip(cal.wires, true, offsets, strict=True):
        x_err = np.append(w.anchor - a, w.offset - d)
        assert float(x_err @ np.linalg.solve(w.covariance, x_err)) < 18.5  # 4 dof, 99.9 %
        assert w.offset_estimated and w.rank == 4


def test_ignoring_the_stretch_biases_the_fit():
    # 150 N on a 0.7 m wire stretches it 3.5 mm: a fit without the tensions is off
    rng = np.random.default_rng(4)
    P, R = excitation()
    f = np.full((len(P), 8), 150.0)
    E = samples(NOMINAL, P, R, f, np.zeros(8), 0.0, rng)
    good = estimate_anchors(EXITS, NOMINAL, P, R, E, tensions=f, axial_stiffness=EA,
                            offsets=[0.0] * 8)  # fmt: skip
    bad = estimate_anchors(EXITS, NOMINAL, P, R, E, offsets=[0.0] * 8, max_uncertainty=1.0)
    assert (
        max(np.linalg.norm(w.anchor - a) for w, a in zip(good.wires, NOMINAL, strict=True)) < 1e-6
    )
    assert max(np.linalg.norm(w.anchor - a) for w, a in zip(bad.wires, NOMINAL, strict=True)) > 2e-3


def test_a_robust_loss_shrugs_off_one_bad_sample():
    rng = np.random.default_rng(5)
    true = NOMINAL + rng.normal(size=NOMINAL.shape) * 0.03
    P, R = excitation()
    E = samples(true, P, R, np.zeros((len(P), 8)), np.zeros(8), 1e-4, rng)
    E[4, 2] += 0.03  # one reading 3 cm off (a wire that had not settled)
    cal = estimate_anchors(EXITS, NOMINAL, P, R, E, offsets=[0.0] * 8, noise_floor=1e-4)
    assert np.linalg.norm(cal.wires[2].anchor - true[2]) < 0.005
    assert cal.wires[2].residual_max > 0.02  # reported, not hidden


def test_poses_at_one_position_do_not_determine_an_anchor():
    P = np.repeat(CENTRE[None], 5, axis=0)
    R = np.repeat(np.eye(3)[None], 5, axis=0)
    E = samples(NOMINAL, P, R, np.zeros((5, 8)), np.zeros(8), 0.0, np.random.default_rng(6))
    with pytest.raises(UnobservableAnchor, match=r"w0: the Jacobian has rank 1 of 3") as info:
        estimate_anchors(EXITS, NOMINAL, P, R, E, offsets=[0.0] * 8)
    assert info.value.wires == tuple(f"w{i}" for i in range(8))


def test_small_poses_do_not_separate_an_anchor_from_its_offset():
    P, R = excitation()
    E = samples(NOMINAL, P, R, np.zeros((len(P), 8)), np.zeros(8), 0.0, np.random.default_rng(7))
    # w3's wire is 0.65 m long at the centre: its tolerance is 1 deg there, tan(1 deg) *
    # 0.65 m = 11.3 mm, above the absolute 10 mm
    length = np.linalg.norm(NOMINAL[3] - CENTRE - EXITS[3])
    assert f"{np.tan(np.radians(1.0)) * length * 1000:.1f}" == "11.3"
    with pytest.raises(
        UnobservableAnchor,
        match=r"w3: 1-sigma [0-9.]+ mm along .* exceeds 11.3 mm \(1.00 deg at its 0.65 m\)",
    ):
        estimate_anchors(EXITS, NOMINAL, P, R, E, noise_floor=1e-4)


def test_only_the_undetermined_anchor_is_named():
    # an anchor 200 m away: the poses turn its wire by 0.1 mrad, so its side is unseen
    # (with the absolute tolerance alone: max_angle 0)
    anchors = np.array([NOMINAL[0], [0.5, 0.5, 200.0]])
    P, R = excitation()
    E = samples(anchors, P, R, np.zeros((len(P), 2)), np.zeros(2), 0.0,
                np.random.default_rng(9), EXITS[[0, 5]])  # fmt: skip
    with pytest.raises(UnobservableAnchor, match=r"determine 1 anchor\(s\): far: 1-sigma") as info:
        estimate_anchors(EXITS[[0, 5]], anchors, P, R, E, offsets=[0.0, 0.0],
                         names=["near", "far"], max_angle=0.0)  # fmt: skip
    assert info.value.wires == ("far",)


def test_a_far_anchor_is_judged_by_the_angle_it_is_known_to():
    # an anchor 8 m away, 0.1 mm noise, +-3 cm poses: its side is known to 17 mm, past
    # the absolute 10 mm but well within 1 deg (140 mm at 8 m); with 0.3 mm poses the
    # angle too is unknown and it is refused
    rng = np.random.default_rng(10)
    true = np.array([[8.0, 0.3, 1.2]])
    nominal = true + [[0.06, -0.08, 0.05]]
    P, R = excitation()
    E = samples(true, P, R, np.zeros((len(P), 1)), np.zeros(1), 1e-4, rng, EXITS[[0]])
    with pytest.raises(UnobservableAnchor, match=r"exceeds 10.0 mm \(condition"):
        estimate_anchors(EXITS[[0]], nominal, P, R, E, offsets=[0.0], noise_floor=1e-4,
                         max_angle=0.0)  # fmt: skip
    (w,) = estimate_anchors(EXITS[[0]], nominal, P, R, E, offsets=[0.0], noise_floor=1e-4).wires
    assert 0.01 < w.anchor_sigma_max < np.tan(np.radians(1.0)) * 8.0
    err = w.anchor - true[0]
    assert float(err @ np.linalg.solve(w.covariance, err)) < 16.3  # 3 dof, 99.9 %
    assert np.linalg.norm(err) < 0.05 < np.linalg.norm(nominal - true)
    P, R = excitation(step=3e-4, angle_deg=0.05)
    E = samples(true, P, R, np.zeros((len(P), 1)), np.zeros(1), 1e-4, rng, EXITS[[0]])
    far = r"exceeds 13[0-9.]+ mm \(1.00 deg at its 7.[0-9]+ m"
    with pytest.raises(UnobservableAnchor, match=far):
        estimate_anchors(EXITS[[0]], nominal, P, R, E, offsets=[0.0], noise_floor=1e-4)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"positions": np.zeros((3, 2))}, r"positions must be \(N, 3\)"),
        ({"rotations": np.zeros((13, 3, 3))}, r"rotations must be rotation matrices"),
        ({"lengths": np.zeros((13, 7))}, r"lengths must be \(poses, wires\) = \(13, 8\)"),
        ({"lengths": np.full((13, 8), np.nan)}, r"lengths contain NaN or inf"),
        ({"anchors_nominal": np.zeros((7, 3))}, r"nominal anchors must be \(8, 3\)"),
        ({"tensions": np.ones((13, 8))}, r"tensions need the wire's axial stiffness EA > 0"),
        ({"tensions": -np.ones((13, 8)), "axial_stiffness": EA}, r"tensions must be >= 0 N"),
        ({"offsets": [0.0]}, r"1 offsets for 8 wires"),
        ({"names": ["a"]}, r"1 names for 8 wires"),
        ({"lengths": np.zeros((13, 8))}, r"encoder lengths must be > 0 m"),
    ],
)
def test_bad_input_is_refused_with_a_reason(change, match):
    P, R = excitation()
    E = samples(NOMINAL, P, R, np.zeros((len(P), 8)), np.zeros(8), 0.0, np.random.default_rng(0))
    kwargs = dict(
        exit_points_in_body=EXITS, anchors_nominal=NOMINAL, positions=P, rotations=R, lengths=E
    )
    kwargs.update(change)
    with pytest.raises(CalibrationError, match=match):
        estimate_anchors(**kwargs)
