"""The simulated tag camera (sim/camera.py): projection, sampling, visibility, pillars."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from cubix_mission.environment import AprilTagPlacement, Pillar
from cubix_mission.errors import ConfigError
from drone.apriltag import TagDetector
from drone.camera_model import GUIDANCE_CAMERA_SCALE, CameraIntrinsics, tello_edu_intrinsics
from sim.camera import (
    NoiseBank,
    PlacedTag,
    Surface,
    TagRenderer,
    pillar_surfaces,
    sample_camera_views,
    tag_transforms_for_pillar,
)
from tests.drone.geometry import look_at, rotation_error_deg, tag_pose

SMALL = tello_edu_intrinsics().scaled(0.5)  # 480 x 360
GUIDANCE = tello_edu_intrinsics().scaled(GUIDANCE_CAMERA_SCALE)  # 320 x 240


def _corners_in_tag(size: float) -> np.ndarray:
    h = 0.5 * size
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def _project(intrinsics: CameraIntrinsics, tag: PlacedTag, transform_camera_to_world):
    """cv2.projectPoints of the tag's black-border corners (the independent reference)."""
    T = np.linalg.inv(transform_camera_to_world) @ tag.transform_tag_to_world
    rvec = cv2.Rodrigues(T[:3, :3])[0]
    px, _ = cv2.projectPoints(
        _corners_in_tag(tag.size), rvec, T[:3, 3], intrinsics.camera_matrix, intrinsics.dist_coeffs
    )
    return px.reshape(4, 2)


def test_rendered_corners_match_project_points(tag_seed=3):
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    tag = PlacedTag(11, 0.15, T_tag)
    renderer = TagRenderer(SMALL, [tag])
    detector = TagDetector(SMALL, 0.15, refinement="subpix")
    rng = np.random.default_rng(tag_seed)
    views = sample_camera_views(rng, T_tag, 12, distance_range=(0.4, 1.5))
    for view in views:
        reference = _project(SMALL, tag, view)
        np.testing.assert_allclose(renderer.tag_corners_in_image(tag, view), reference, atol=1e-9)
        found = detector.detect_corners(renderer.render(view, rng))
        assert [i for i, _ in found] == [11]
        assert np.max(np.linalg.norm(found[0][1] - reference, axis=1)) < 1.0


def test_rendered_corners_match_project_points_with_distortion():
    K = CameraIntrinsics(480, 360, 455.0, 458.0, 236.0, 182.0, dist=(-0.3, 0.1, 0.001, -0.002, 0.0))
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    tag = PlacedTag(4, 0.2, T_tag)
    view = look_at([0.9, 0.3, 1.15], [0.0, 0.0, 1.0])
    view[:3, :3] = view[:3, :3] @ cv2.Rodrigues(np.array([0.15, 0.2, 0.0]))[0]  # tag off-centre
    image = TagRenderer(K, [tag]).render(view, np.random.default_rng(0))
    found = TagDetector(K, 0.2, refinement="subpix").detect_corners(image)
    reference = _project(K, tag, view)
    ideal = TagRenderer(K, [tag]).tag_corners_in_image(tag, view)
    assert np.max(np.linalg.norm(found[0][1] - reference, axis=1)) < 1.0
    assert np.max(np.linalg.norm(ideal - reference, axis=1)) > 2.0  # distortion is really there


def test_tag_pixels_are_black_inside_and_white_outside_each_corner():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    tag = PlacedTag(0, 0.2, T_tag)
    renderer = TagRenderer(SMALL, [tag], blur_sigma=0.0)
    view = look_at([0.6, -0.15, 1.1], [0.0, 0.0, 1.0])
    image = renderer.render(view).astype(float)
    corners = _project(SMALL, tag, view)
    centre = corners.mean(axis=0)
    for corner in corners:
        inward = (centre - corner) / np.linalg.norm(centre - corner)
        u, v = np.rint(corner + 3.0 * inward).astype(int)
        assert image[v, u] == pytest.approx(renderer.black_level, abs=1.0)
        u, v = np.rint(corner - 3.0 * inward).astype(int)
        assert image[v, u] == pytest.approx(renderer.white_level, abs=1.0)


def test_edges_are_area_sampled_at_sub_pixel_positions():
    """Each pixel holds the area fraction of white and black it covers.

    Across a vertical edge at column ``e`` (white on the left), the white
    fractions ``(v - black) / (white - black)`` of pixels ``a..b`` sum to
    ``e - (a - 1/2)`` exactly.
    """
    T_tag = tag_pose([0.0, 0.0137, 1.0], [1.0, 0.0, 0.0])
    tag = PlacedTag(0, 0.2, T_tag)
    renderer = TagRenderer(SMALL, [tag], blur_sigma=0.0)
    view = look_at([1.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    image = renderer.render(view).astype(float)
    corners = _project(SMALL, tag, view)
    left_edge_u = corners[0, 0]
    assert abs(left_edge_u - round(left_edge_u)) > 0.1  # really between pixel centres
    row = image[int(round(corners[:, 1].mean()))]
    a = int(math.floor(left_edge_u)) - 3
    white = (row[a : a + 7] - renderer.black_level) / (renderer.white_level - renderer.black_level)
    assert white[0] == pytest.approx(1.0, abs=0.01) and white[-1] == pytest.approx(0.0, abs=0.01)
    assert a - 0.5 + white.sum() == pytest.approx(left_edge_u, abs=0.03)


def test_tag_partly_behind_the_camera_or_seen_from_behind_is_not_drawn():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(SMALL, [PlacedTag(0, 0.3, T_tag)])
    empty = TagRenderer(SMALL, [])
    # Camera inside the tag's square, looking along it: two corners behind the camera.
    inside = look_at([0.05, 0.0, 1.0], [0.05, 1.0, 1.0])
    np.testing.assert_array_equal(renderer.render(inside), empty.render(inside))
    behind = look_at([-1.0, 0.0, 1.0], [0.0, 0.0, 1.0])  # sees the back of the tag
    np.testing.assert_array_equal(renderer.render(behind), empty.render(behind))
    front = look_at([1.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    assert np.abs(renderer.render(front).astype(int) - empty.render(front)).max() > 100


def test_near_surface_hides_the_tag_behind_it():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    wall = Surface(1.0, 1.0, tag_pose([0.5, 0.0, 1.0], [1.0, 0.0, 0.0]))
    view = look_at([1.5, 0.0, 1.0], [0.0, 0.0, 1.0])
    detector = TagDetector(SMALL, 0.15)
    seen = TagRenderer(SMALL, [PlacedTag(2, 0.15, T_tag)]).render(view)
    hidden = TagRenderer(SMALL, [PlacedTag(2, 0.15, T_tag)], surfaces=[wall]).render(view)
    assert [d.tag_id for d in detector.detect(seen)] == [2]
    assert detector.detect(hidden) == []


def test_render_is_deterministic_and_noise_has_the_configured_sigma():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(SMALL, [PlacedTag(0, 0.15, T_tag)], noise_sigma=3.0)
    view = look_at([1.2, 0.1, 1.1], [0.0, 0.0, 1.0])
    a = renderer.render(view, np.random.default_rng(42))
    b = renderer.render(view, np.random.default_rng(42))
    c = renderer.render(view, np.random.default_rng(43))
    clean = renderer.render(view)
    np.testing.assert_array_equal(a, b)
    assert np.any(a != c)
    np.testing.assert_array_equal(clean, renderer.render(view))
    residual = a.astype(float) - clean
    assert residual.std() == pytest.approx(3.0, rel=0.1)


def test_pillar_tags_sit_on_their_faces_facing_outward():
    pillar = Pillar(
        name="p",
        position=np.array([2.0, -1.0]),
        size=np.array([0.35, 0.70]),
        z_bottom=0.0,
        z_top=3.0,
        tags=(
            AprilTagPlacement(1, "+x", 0.15, 1.2, offset=0.2),
            AprilTagPlacement(2, "-x", 0.15, 1.2),
            AprilTagPlacement(3, "+y", 0.15, 1.5, offset=-0.05),
            AprilTagPlacement(4, "-y", 0.15, 1.5),
        ),
    )
    placed = tag_transforms_for_pillar(pillar)
    expected_normal = {1: [1, 0, 0], 2: [-1, 0, 0], 3: [0, 1, 0], 4: [0, -1, 0]}
    half_depth = {1: 0.175, 2: 0.175, 3: 0.35, 4: 0.35}
    for tag_id, size, T in placed:
        R, p = T[:3, :3], T[:3, 3]
        assert size == 0.15
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], expected_normal[tag_id])
        np.testing.assert_allclose(R[:, 1], [0, 0, 1])
        # On the face plane: the distance from the axis along the normal is half the depth.
        assert (p[:2] - pillar.position) @ R[:2, 2] == pytest.approx(half_depth[tag_id])
    # A positive offset moves the tag to the right of a viewer facing the face.
    T1 = placed[0].transform_tag_to_world
    face_centre = np.array([2.175, -1.0, 1.2])
    view = look_at(face_centre + [1.5, 0.0, 0.0], face_centre)
    corners = TagRenderer(SMALL, placed).tag_corners_in_image(placed[0], view)
    assert corners[:, 0].mean() > SMALL.cx + 20
    np.testing.assert_allclose(T1[:3, 3], face_centre + [0.0, 0.2, 0.0])


def test_pillar_surfaces_are_the_four_outward_faces():
    pillar = Pillar("p", np.array([0.0, 0.0]), np.array([0.35, 0.70]), 1.0, 3.0)
    surfaces = pillar_surfaces(pillar)
    assert sorted(round(s.width, 3) for s in surfaces) == [0.35, 0.35, 0.7, 0.7]
    for s in surfaces:
        T = s.transform_surface_to_world
        assert s.height == pytest.approx(2.0)
        assert T[2, 3] == pytest.approx(2.0)
        assert T[:2, 3] @ T[:2, 2] > 0.0  # the face centre lies outward along its normal


@pytest.mark.parametrize(
    ("placement", "match"),
    [
        (AprilTagPlacement(1, "top", 0.15, 1.0), r"unknown face 'top'; choose one of"),
        (
            AprilTagPlacement(1, "+y", 0.4, 1.0),
            r"size 0.4 m at offset 0.0 m does not fit on face \+y",
        ),
        (
            AprilTagPlacement(1, "-x", 0.15, 1.0, offset=0.3),
            r"0.3 m does not fit on face -x \(0.7 m wide\)",
        ),
        (AprilTagPlacement(1, "-y", 0.15, 2.95), r"is outside the pillar \[0.0, 3.0\] m"),
    ],
)
def test_bad_tag_placements_raise(placement, match):
    pillar = Pillar("p", np.array([0.0, 0.0]), np.array([0.35, 0.70]), 0.0, 3.0, (placement,))
    with pytest.raises(ConfigError, match=match):
        tag_transforms_for_pillar(pillar)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tags": [(600, 0.1, np.eye(4))]}, r"tag id 600 is not in tag36h11 \(0..586\)"),
        ({"tags": [(1, -0.1, np.eye(4))]}, "size must be positive"),
        ({"tags": [(1, 0.1, np.eye(3))]}, "transform must be 4x4"),
        ({"tags": [], "noise_sigma": -1.0}, "noise_sigma must be >= 0"),
        ({"tags": [], "supersampling": 0}, "supersampling must be a whole 1..8, got 0"),
    ],
)
def test_bad_renderer_configuration_raises(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        TagRenderer(SMALL, **kwargs)


def test_pose_error_at_the_guidance_camera_is_within_the_documented_bound():
    """docs/apriltag.md (camera resolution and rate): at 320 x 240, 0.4-2 m from a
    0.12 m tag on a pillar face, the tag is found in >= 95 % of frames, >= 85 % give
    a pose, median error < 3 mm and < 1 deg against the rendered truth."""
    assert (GUIDANCE.width, GUIDANCE.height) == (320, 240)
    pillar = Pillar(
        "p",
        np.array([0.0, 1.4]),
        np.array([0.35, 0.70]),
        0.6,
        2.6,
        (AprilTagPlacement(0, "+x", 0.12, 1.77),),
    )
    (tag,) = tag_transforms_for_pillar(pillar)
    renderer = TagRenderer(GUIDANCE, [tag], pillar_surfaces(pillar))
    detector = TagDetector(GUIDANCE, 0.12)
    rng = np.random.default_rng(5)
    views = sample_camera_views(rng, tag.transform_tag_to_world, 40, distance_range=(0.4, 2.0))
    noise = renderer.noise_bank(np.random.default_rng(1))
    found, t_err, r_err = 0, [], []
    for view in views:
        detections = detector.detect(renderer.render(view, noise))
        found += [d.tag_id for d in detections] == [0]
        for d in (d for d in detections if d.ok):
            truth = np.linalg.inv(view) @ tag.transform_tag_to_world
            T = d.transform_tag_to_camera
            t_err.append(np.linalg.norm(T[:3, 3] - truth[:3, 3]))
            r_err.append(rotation_error_deg(T[:3, :3], truth[:3, :3]))
    assert found >= 0.95 * len(views)
    assert len(t_err) >= 0.85 * len(views)
    assert np.median(t_err) < 0.003
    assert np.median(r_err) < 1.0


def test_culled_tags_cost_no_warp_and_a_visible_tag_one_over_its_bounding_box():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    tag = PlacedTag(0, 0.15, T_tag)
    renderer = TagRenderer(SMALL, [tag], blur_sigma=0.0)
    empty = TagRenderer(SMALL, [], blur_sigma=0.0)
    # Facing the tag but turned 60 deg away: the tag is outside the 55 deg field of view.
    for away in (
        look_at([1.0, 0.0, 1.0], [1.0 - math.cos(1.05), math.sin(1.05), 1.0]),
        look_at([1.0, 0.0, 1.0], [0.0, 0.0, 2.2]),  # tag below the image
        look_at([-1.0, 0.0, 1.0], [0.0, 0.0, 1.0]),  # behind the tag
    ):
        before = renderer.tag_warps
        np.testing.assert_array_equal(renderer.render(away), empty.render(away))
        assert renderer.tag_warps == before
    view = look_at([1.0, 0.1, 1.1], [0.0, 0.0, 1.0])
    before, samples = renderer.tag_warps, renderer.tag_warp_samples
    drawn = renderer.render(view).astype(int) - empty.render(view)
    assert renderer.tag_warps == before + 1
    # the warp covered the bounding box of the tag's square with its quiet zone
    # (10 / 8 of the tag), not the frame, and changed nothing outside it
    quiet = PlacedTag(0, 0.15 * 10 / 8, T_tag)
    corners = renderer.tag_corners_in_image(quiet, view)
    box = np.prod(np.ptp(corners, axis=0) + 2.0)
    ss = renderer.supersampling
    assert 0 < renderer.tag_warp_samples - samples <= ss * ss * box < SMALL.width * SMALL.height
    v, u = np.nonzero(drawn)
    assert u.min() >= corners[:, 0].min() - 1 and u.max() <= corners[:, 0].max() + 1
    assert v.min() >= corners[:, 1].min() - 1 and v.max() <= corners[:, 1].max() + 1
    # half in the image: still one warp, and the visible half detected at the border
    edge = look_at([1.0, 0.0, 1.0], [0.0, -0.5, 1.0])
    before = renderer.tag_warps
    assert np.any(renderer.render(edge) != empty.render(edge))
    assert renderer.tag_warps == before + 1


def test_occlusion_does_not_depend_on_the_order_things_are_listed():
    """Painter's order comes from depth, not from the lists: a near wall half hides a
    tag on a far wall and carries a tag of its own; listed either way, the same image."""
    far = Surface(1.0, 1.0, tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]))
    near = Surface(0.3, 0.3, tag_pose([0.5, 0.45, 1.0], [1.0, 0.0, 0.0]))
    tag_far = PlacedTag(3, 0.15, tag_pose([0.0, 0.45, 1.0], [1.0, 0.0, 0.0]))
    tag_near = PlacedTag(4, 0.08, tag_pose([0.5, 0.4, 1.0], [1.0, 0.0, 0.0]))
    view = look_at([1.5, 0.0, 1.0], [0.0, 0.0, 1.0])
    kw = {"blur_sigma": 0.0}
    a = TagRenderer(SMALL, [tag_far, tag_near], [far, near], **kw).render(view)
    b = TagRenderer(SMALL, [tag_near, tag_far], [near, far], **kw).render(view)
    np.testing.assert_array_equal(a, b)
    # the near wall hides the far tag: on it, only the wall and its own tag show
    renderer = TagRenderer(SMALL, [tag_near], [near], **kw)
    on_near = renderer.render(view)
    inside = on_near != TagRenderer(SMALL, [], [], **kw).render(view)
    np.testing.assert_array_equal(a[inside], on_near[inside])
    # ... and the far tag shows beside it
    only_far = TagRenderer(SMALL, [tag_far], [far], **kw).render(view)
    beside = ~inside & (only_far != TagRenderer(SMALL, [], [far], **kw).render(view))
    assert beside.sum() > 500
    np.testing.assert_array_equal(a[beside], only_far[beside])


def test_noise_bank_same_seed_same_frames_different_seed_different():
    T_tag = tag_pose([0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    renderer = TagRenderer(SMALL, [PlacedTag(0, 0.15, T_tag)], noise_sigma=3.0)
    view = look_at([1.2, 0.1, 1.1], [0.0, 0.0, 1.0])

    def frames(seed):
        bank = renderer.noise_bank(np.random.default_rng(seed))
        return [renderer.render(view, bank) for _ in range(5)]

    a, b, c = frames(42), frames(42), frames(43)
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        assert np.any(x != z)
    # each frame has its own noise, of the configured sigma
    clean = renderer.render(view).astype(float)
    assert all(np.any(a[0] != f) for f in a[1:])
    assert (a[0] - clean).std() == pytest.approx(3.0, rel=0.1)
    assert (a[0] - clean).mean() == pytest.approx(0.0, abs=0.1)


def test_noise_bank_is_drawn_once_then_one_offset_per_frame():
    rng, reference = np.random.default_rng(7), np.random.default_rng(7)
    bank = NoiseBank(rng, (240, 320), 2.0, count=3, pad=8)
    images = reference.standard_normal((3, 248, 328), dtype=np.float32) * np.float32(2.0)
    np.testing.assert_array_equal(bank.images, images)
    for _ in range(4):
        k, dy, dx = reference.integers(0, (3, 9, 9))
        np.testing.assert_array_equal(bank.next(), images[k, dy : dy + 240, dx : dx + 320])
    renderer = TagRenderer(SMALL, [])
    with pytest.raises(ConfigError, match=r"noise bank is \(240, 320\) px .* make it with"):
        renderer.render(np.eye(4), bank)


def test_fleet_cameras_draw_their_noise_bank_from_the_run_seed():
    from cubix_mission.environment import Environment
    from cubix_mission.robot import load_robot
    from sim import SimWorld

    pillar = Pillar("p", np.array([0.0, 1.4]), np.array([0.35, 0.70]), 0.6, 2.6)

    def first_frames(seed):
        world = SimWorld(load_robot("cubix"), Environment(pillars=(pillar,)), seed=seed)
        world.add_drone("d", (0.6, 1.4, 0.0), math.pi)
        link = world.create_drone_link("d", camera_scale=0.25, latency=0.0)
        link.connect()
        out = []
        for k in range(3):
            world.sleep_until(0.05 + k / link.rate_hz)
            out.append(link.frame().image)
        return out

    a, b, c = first_frames(0), first_frames(0), first_frames(1)
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        assert np.any(x != z)


def test_render_rejects_a_bad_pose():
    with pytest.raises(ConfigError, match=r"must be 4x4, got shape \(3, 3\)"):
        TagRenderer(SMALL, []).render(np.eye(3))
