"""AprilTag detection and pose on rendered images, plausibility checks, bad inputs."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cubix_mission.errors import ConfigError
from drone.apriltag import (
    DEFAULT_REFINEMENT,
    Refinement,
    TagDetector,
    TagPoseLimits,
    TagQuality,
    assess_pose,
    estimate_tag_pose,
    tag_object_points,
)
from drone.camera_model import (
    CameraIntrinsics,
    InvalidImageError,
    tello_edu_intrinsics,
    transform_camera_to_world_from_flu,
)
from sim.camera import PlacedTag, TagRenderer, sample_camera_views
from tests.drone.geometry import look_at, rotation_error_deg, tag_pose

FULL = tello_edu_intrinsics()  # 960 x 720
SMALL = FULL.scaled(0.5)  # 480 x 360
SIZE = 0.15  # [m]


def _truth(view, transform_tag_to_world):
    return np.linalg.inv(view) @ transform_tag_to_world


def _project(intrinsics, transform_tag_to_camera, size=SIZE):
    rvec = cv2.Rodrigues(transform_tag_to_camera[:3, :3])[0]
    px, _ = cv2.projectPoints(
        tag_object_points(size),
        rvec,
        transform_tag_to_camera[:3, 3],
        intrinsics.camera_matrix,
        intrinsics.dist_coeffs,
    )
    return px.reshape(4, 2)


def _frontal(distance):
    """transform_tag_to_camera of a tag squarely facing the camera on its axis."""
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # tag x right, y up (= -y optical), z at the camera
    T[:3, 3] = [0.0, 0.0, distance]
    return T


def _pose_errors(intrinsics, count, seed, distance_range=(0.5, 3.0)):
    """Translation [m] and rotation [deg] errors of accepted poses, and the accepted fraction."""
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(intrinsics, [PlacedTag(8, SIZE, T_tag)])
    detector = TagDetector(intrinsics, SIZE)
    rng = np.random.default_rng(seed)
    t_err, r_err = [], []
    for view in sample_camera_views(rng, T_tag, count, distance_range=distance_range):
        good = [d for d in detector.detect(renderer.render(view, rng)) if d.ok]
        if good:
            truth = _truth(view, T_tag)
            T = good[0].transform_tag_to_camera
            t_err.append(np.linalg.norm(T[:3, 3] - truth[:3, 3]))
            r_err.append(rotation_error_deg(T[:3, :3], truth[:3, :3]))
    return np.array(t_err), np.array(r_err), len(t_err) / count


def test_default_refinement_is_the_measured_choice():
    assert DEFAULT_REFINEMENT is Refinement.EDGES
    assert TagDetector(SMALL, SIZE).refinement is Refinement.EDGES


def test_pose_accuracy_at_random_poses_480x360():
    t_err, r_err, accepted = _pose_errors(SMALL, 60, seed=11)
    assert accepted >= 0.9
    assert np.median(t_err) < 0.02
    assert np.median(r_err) < 2.0


def test_pose_accuracy_at_random_poses_960x720():
    t_err, r_err, accepted = _pose_errors(FULL, 15, seed=12)
    assert accepted >= 0.9
    assert np.median(t_err) < 0.02
    assert np.median(r_err) < 2.0


@pytest.mark.parametrize("distance", [0.8, 1.5, 2.5])
def test_tag_straight_ahead_is_at_optical_z(distance):
    T_tag = tag_pose([0.0, 0.0, 1.0], [-1.0, 0.0, 0.0])  # faces -x, towards the drone
    T_flu = np.eye(4)
    T_flu[:3, 3] = [-distance, 0.0, 1.0]  # level camera looking along +x at the tag
    view = transform_camera_to_world_from_flu(T_flu)
    image = TagRenderer(FULL, [PlacedTag(3, SIZE, T_tag)]).render(view, np.random.default_rng(0))
    (d,) = TagDetector(FULL, SIZE).detect(image)
    assert d.ok and d.tag_id == 3
    np.testing.assert_allclose(d.transform_tag_to_camera[:3, 3], [0.0, 0.0, distance], atol=0.005)
    # A frontal view pins the tilt only weakly (the IPPE ambiguity): degrees, not tenths.
    assert rotation_error_deg(d.transform_tag_to_camera[:3, :3], _frontal(distance)[:3, :3]) < 3.0
    assert d.distance == pytest.approx(distance, abs=0.005)
    assert d.view_angle < math.radians(3.0)


def test_tag_left_of_and_above_the_camera_is_at_negative_optical_x_and_y():
    T_tag = tag_pose([2.0, 0.4, 1.3], [-1.0, 0.0, 0.0])  # FLU y > 0 (left), z > 0 (above)
    T_flu = np.eye(4)
    T_flu[:3, 3] = [0.0, 0.0, 1.0]
    image = TagRenderer(FULL, [PlacedTag(3, SIZE, T_tag)]).render(
        transform_camera_to_world_from_flu(T_flu), np.random.default_rng(0)
    )
    (d,) = TagDetector(FULL, SIZE).detect(image)
    x, y, z = d.transform_tag_to_camera[:3, 3]
    assert x == pytest.approx(-0.4, abs=0.01)
    assert y == pytest.approx(-0.3, abs=0.01)
    assert z == pytest.approx(2.0, abs=0.01)


def test_pose_accounts_for_lens_distortion():
    K = CameraIntrinsics(480, 360, 455.0, 458.0, 236.0, 182.0, dist=(-0.3, 0.1, 0.001, -0.002, 0.0))
    K_pinhole = CameraIntrinsics(480, 360, 455.0, 458.0, 236.0, 182.0)
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(K, [PlacedTag(4, SIZE, T_tag)])
    rng = np.random.default_rng(9)
    errors, pinhole_errors = [], []
    for view in sample_camera_views(rng, T_tag, 8, (0.6, 1.5), max_off_axis=math.radians(20.0)):
        image = renderer.render(view, rng)
        truth = _truth(view, T_tag)[:3, 3]
        for intrinsics, errs in ((K, errors), (K_pinhole, pinhole_errors)):
            for d in TagDetector(intrinsics, SIZE).detect(image):
                if d.position_tag_in_camera is not None:
                    errs.append(np.linalg.norm(d.position_tag_in_camera - truth))
    assert len(errors) >= 6
    assert np.median(errors) < 0.005
    assert np.median(pinhole_errors) > 2 * np.median(errors)


def test_nearly_edge_on_tag_gives_no_pose():
    T_tag = tag_pose([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(FULL, [PlacedTag(1, SIZE, T_tag)])
    detector = TagDetector(FULL, SIZE)
    qualities = []
    for angle_deg in (77.0, 79.0, 81.0, 83.0):
        a = math.radians(angle_deg)
        view = look_at([0.8 * math.cos(a), 0.8 * math.sin(a), 0.0], [0.0, 0.0, 0.0])
        for d in detector.detect(renderer.render(view, np.random.default_rng(1))):
            assert d.transform_tag_to_camera is None and d.position_tag_in_camera is None
            qualities.append(d.quality)
    assert qualities and set(qualities) == {TagQuality.EDGE_ON}
    a = math.radians(70.0)  # within the limit: accepted
    view = look_at([0.8 * math.cos(a), 0.8 * math.sin(a), 0.0], [0.0, 0.0, 0.0])
    (d,) = detector.detect(renderer.render(view, np.random.default_rng(1)))
    assert d.ok and math.degrees(d.view_angle) == pytest.approx(70.0, abs=1.0)


def test_tag_cut_by_the_image_border_gives_no_pose():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(SMALL, [PlacedTag(1, SIZE, T_tag)])
    detector = TagDetector(SMALL, SIZE)
    position = np.array([1.0, -0.5, 1.2])  # 27 deg off the tag normal: unambiguous
    inside_ok, cut = 0, 0
    for target_y in np.linspace(0.4, 1.2, 33):  # turn right: the tag slides out to the left
        view = look_at(position, [0.0, target_y, 1.1])
        leftmost = renderer.tag_corners_in_image(renderer.tags[0], view)[:, 0].min()
        detections = detector.detect(renderer.render(view, np.random.default_rng(2)))
        if leftmost + 0.5 < 5.0:  # cut, or within the 5 px border margin
            cut += 1
            assert all(d.transform_tag_to_camera is None for d in detections)
            assert all(d.quality is TagQuality.AT_BORDER for d in detections)
        elif leftmost > 15.0:
            inside_ok += sum(d.ok for d in detections)
    assert cut >= 5 and inside_ok >= 5


def test_corner_within_the_border_margin_is_rejected():
    corners = _project(SMALL, _frontal(1.0))
    corners += [3.0 - corners[:, 0].min(), 0.0]  # leftmost corner 3 px from the centre of column 0
    d = estimate_tag_pose(1, corners, SIZE, SMALL)
    assert d.quality is TagQuality.AT_BORDER and d.transform_tag_to_camera is None
    corners += [4.0, 0.0]
    assert estimate_tag_pose(1, corners, SIZE, SMALL).ok


def test_ambiguous_far_tags_are_rejected_but_keep_their_position():
    """Corners with noise comparable to the perspective cue: both IPPE solutions fit."""
    rng = np.random.default_rng(21)
    T = _frontal(5.0)
    T[:3, :3] = T[:3, :3] @ cv2.Rodrigues(np.array([0.0, math.radians(15.0), 0.0]))[0]
    exact = _project(FULL, T)
    noisy_verdicts = []
    for _ in range(40):
        d = estimate_tag_pose(1, exact + rng.normal(0.0, 0.4, (4, 2)), SIZE, FULL)
        noisy_verdicts.append(d.quality)
        if d.quality is TagQuality.AMBIGUOUS:
            assert d.ambiguity > 0.3 and d.transform_tag_to_camera is None
            np.testing.assert_allclose(d.position_tag_in_camera, T[:3, 3], atol=0.3)
    assert noisy_verdicts.count(TagQuality.AMBIGUOUS) >= 20
    clean = estimate_tag_pose(1, exact + rng.normal(0.0, 0.01, (4, 2)), SIZE, FULL)
    assert clean.ok and clean.ambiguity < 0.3
    assert rotation_error_deg(clean.transform_tag_to_camera[:3, :3], T[:3, :3]) < 1.0


def test_small_far_frontal_rendered_tag_is_mostly_ambiguous():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(FULL, [PlacedTag(9, SIZE, T_tag)])
    detector = TagDetector(FULL, SIZE)
    rng = np.random.default_rng(5)
    views = sample_camera_views(rng, T_tag, 20, (5.5, 7.0), max_view_angle=math.radians(3.0))
    verdicts = []
    for view in views:
        for d in detector.detect(renderer.render(view, rng)):
            verdicts.append(d.quality)
            if d.position_tag_in_camera is not None:
                truth = _truth(view, T_tag)[:3, 3]
                assert np.linalg.norm(d.position_tag_in_camera - truth) < 0.1
    assert verdicts.count(TagQuality.AMBIGUOUS) >= 10


def test_mirrored_corner_order_is_a_tag_facing_away():
    corners = _project(FULL, _frontal(1.5) @ _tilt(0.3, 0.2))
    assert estimate_tag_pose(1, corners, SIZE, FULL).ok
    d = estimate_tag_pose(1, corners[::-1], SIZE, FULL)
    assert d.quality is TagQuality.FACING_AWAY and d.transform_tag_to_camera is None


def _tilt(ax, ay):
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([ax, ay, 0.0]))[0]
    return T


def test_assess_pose_checks_in_order():
    limits = TagPoseLimits()
    R = _frontal(1.0)[:3, :3]

    def verdict(R=R, t=(0.0, 0.0, 1.0), error=0.1, ambiguity=0.05, disagreement=0.5):
        return assess_pose(R, np.array(t), error, ambiguity, disagreement, limits)[0]

    assert verdict() is TagQuality.GOOD
    assert verdict(t=(0.0, 0.0, -1.0)) is TagQuality.BEHIND_CAMERA
    assert verdict(R=np.eye(3)) is TagQuality.FACING_AWAY
    assert verdict(error=2.5) is TagQuality.HIGH_REPROJECTION_ERROR
    assert verdict(t=(0.0, 0.0, 8.5)) is TagQuality.TOO_FAR
    edge_on = R @ cv2.Rodrigues(np.array([0.0, math.radians(80.0), 0.0]))[0]
    assert verdict(R=edge_on) is TagQuality.EDGE_ON
    assert verdict(ambiguity=0.8) is TagQuality.AMBIGUOUS
    # Ambiguous but the two solutions agree (near-frontal): either is right.
    assert verdict(ambiguity=0.8, disagreement=math.radians(1.0)) is TagQuality.GOOD
    assert verdict(ambiguity=math.nan) is TagQuality.GOOD  # a single solution


def test_exactly_frontal_square_corners_still_give_a_pose():
    """IPPE returns nan for an exact similarity of the square; SQPnP stands in."""
    corners = np.array([[446.0, 325.0], [514.0, 326.0], [513.0, 394.0], [445.0, 393.0]])
    ippe = cv2.solvePnPGeneric(
        tag_object_points(SIZE),
        corners.reshape(4, 1, 2),
        FULL.camera_matrix,
        FULL.dist_coeffs,
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )
    assert np.isnan(ippe[1][0]).all()  # the degenerate case this guards against
    d = estimate_tag_pose(1, corners, SIZE, FULL)
    assert d.ok and math.isnan(d.ambiguity)
    side_px = np.hypot(68.0, 1.0)
    assert d.distance == pytest.approx(920.0 * SIZE / side_px, rel=0.01)


def test_sizes_per_id_and_unknown_ids():
    T_a = tag_pose([0.0, -0.3, 1.0], [1.0, 0.0, 0.0])
    T_b = tag_pose([0.0, 0.3, 1.0], [1.0, 0.0, 0.0])
    T_c = tag_pose([0.0, 0.0, 1.35], [1.0, 0.0, 0.0])
    tags = [PlacedTag(1, 0.10, T_a), PlacedTag(2, 0.20, T_b), PlacedTag(3, 0.15, T_c)]
    view = look_at([1.5, 0.0, 1.1], [0.0, 0.0, 1.1])
    image = TagRenderer(SMALL, tags).render(view, np.random.default_rng(3))
    detections = TagDetector(SMALL, {1: 0.10, 2: 0.20}).detect(image)
    assert [d.tag_id for d in detections] == [1, 2, 3]
    for d, tag in zip(detections[:2], tags[:2], strict=True):
        assert d.ok
        truth = _truth(view, tag.transform_tag_to_world)[:3, 3]
        assert np.linalg.norm(d.transform_tag_to_camera[:3, 3] - truth) < 0.01
    assert detections[2].quality is TagQuality.UNKNOWN_SIZE


def test_edge_refinement_beats_subpix_corners():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    tag = PlacedTag(6, SIZE, T_tag)
    renderer = TagRenderer(SMALL, [tag])
    rng = np.random.default_rng(8)
    errors = {Refinement.SUBPIX: [], Refinement.EDGES: []}
    views = sample_camera_views(rng, T_tag, 10, (0.5, 2.0))
    images = [renderer.render(view, rng) for view in views]
    for refinement, errs in errors.items():
        detector = TagDetector(SMALL, SIZE, refinement=refinement)
        for view, image in zip(views, images, strict=True):
            (found,) = detector.detect_corners(image)
            errs.append(np.linalg.norm(found[1] - renderer.tag_corners_in_image(tag, view), axis=1))
    subpix, edges = np.mean(errors[Refinement.SUBPIX]), np.mean(errors[Refinement.EDGES])
    assert edges < 0.5 * subpix
    assert edges < 0.1  # [px]


@pytest.mark.parametrize("refinement", ["none", "subpix", "apriltag", "edges"])
def test_every_refinement_finds_the_tag(refinement):
    K = SMALL  # so the APRILTAG refinement stays fast
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    view = look_at([0.7, 0.45, 1.1], [0.0, 0.0, 1.0])  # 33 deg off the normal
    image = TagRenderer(K, [PlacedTag(30, SIZE, T_tag)]).render(view, np.random.default_rng(4))
    (d,) = TagDetector(K, SIZE, refinement=refinement).detect(image)
    assert d.ok and d.tag_id == 30
    truth = _truth(view, T_tag)[:3, 3]
    assert np.linalg.norm(d.transform_tag_to_camera[:3, 3] - truth) < 0.03


def test_bgr_and_grey_give_the_same_detections():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    grey = TagRenderer(SMALL, [PlacedTag(5, SIZE, T_tag)]).render(
        look_at([1.0, 0.1, 1.0], [0.0, 0.0, 1.0]), np.random.default_rng(0)
    )
    detector = TagDetector(SMALL, SIZE)
    (a,) = detector.detect(grey)
    (b,) = detector.detect(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
    np.testing.assert_allclose(a.corners, b.corners)


def test_nothing_found_in_an_empty_image():
    assert TagDetector(SMALL, SIZE).detect(np.full((360, 480), 128, np.uint8)) == []


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"refinement": "fast"}, r"unknown corner refinement 'fast'; choose one of \['none'"),
        ({"family": "tag25h9"}, r"unknown tag family 'tag25h9'; supported: \['tag36h11'\]"),
        ({"tag_size": 0.0}, r"tag_size must be a positive length \[m\], got 0.0"),
        ({"tag_size": {3: 0.1, 4: -0.2}}, r"tag_size\[4\] must be a positive length"),
    ],
)
def test_bad_detector_configuration_raises(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        TagDetector(**{"intrinsics": SMALL, "tag_size": SIZE, **kwargs})


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((360, 480), np.float64), "dtype must be uint8, got float64"),
        (np.zeros((360, 480, 2), np.uint8), r"shape must be \(H, W\) grey"),
        (np.zeros((720, 960), np.uint8), "image is 960 x 720 px but the intrinsics are 480 x 360"),
        ("frame.png", "must be a numpy uint8 array"),
    ],
)
def test_bad_images_raise(image, match):
    with pytest.raises(InvalidImageError, match=match):
        TagDetector(SMALL, SIZE).detect(image)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_range": -1.0}, r"max_range must be finite and >= 0, got -1.0"),
        ({"max_view_angle": 2.0}, r"max_view_angle must be <= pi/2 rad"),
    ],
)
def test_bad_limits_raise(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        TagPoseLimits(**kwargs)


def test_edge_refinement_linspace_is_numpys_to_the_bit():
    """The edge fit's sample positions come from a compiled linspace: the same floats
    as ``np.linspace`` (so the refined corners did not move when it replaced it)."""
    from drone.corner_refinement import _linspace

    rng = np.random.default_rng(3)
    for _ in range(2000):
        start = rng.uniform(-5.0, 5.0)
        stop, num = start + rng.uniform(0.01, 10.0), int(rng.integers(2, 80))
        np.testing.assert_array_equal(_linspace(start, stop, num), np.linspace(start, stop, num))
