"""A renderer of AprilTags on pillar faces, for the simulated drones' cameras.

The camera is an ideal pinhole in OpenCV's optical frame (``camera``: x right,
y down, z forward; see :mod:`drone.camera_model`, which also converts from the
FLU camera body frame ``camera_flu`` with
:func:`drone.camera_model.transform_camera_to_world_from_flu`). A planar
rectangle with pose ``T = transform_<plane>_to_camera = [R | t]`` maps its
plane point ``(x, y, 0)`` to the pixel

.. math::

    \\lambda \\, (u, v, 1)^T = K \\, [r_1 \\; r_2 \\; t] \\, (x, y, 1)^T,

a homography, so each tag texture is drawn with ``cv2.warpPerspective`` from
texture pixels through ``K [r1 r2 t] A`` (``A``: texture pixel -> plane metres,
pixel centres at integers). Occlusion is a z-buffer: each pixel keeps the
nearest plane, whose depth along the optical axis is ``z = (n . t) / (n . K^-1 (u, v, 1))``.
Distortion, when the intrinsics have some, is applied afterwards by
resampling the ideal image at the undistorted position of every pixel.

Tag frame (as in :mod:`drone.apriltag`): origin at the tag centre, z out of
the face, x to the tag's right and y up as seen when looking at the tag. The
36h11 texture is ``cv2.aruco.generateImageMarker(..., borderBits=1)`` (8 x 8
cells; its black border edge is the tag size) with a white quiet zone around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import cv2
import numpy as np

from cubix_mission.environment import Pillar
from cubix_mission.errors import ConfigError
from drone.camera_model import CameraIntrinsics

__all__ = [
    "PlacedTag",
    "Surface",
    "TagRenderer",
    "pillar_surfaces",
    "sample_camera_views",
    "tag_transforms_for_pillar",
]

_TAG_CELLS = 8  # 6 x 6 data bits + a 1-cell black border
_SUPERSAMPLING = 4  # samples per pixel along each axis when drawing a tag
_SUPERSAMPLED_AREA_PX = 300_000  # larger tag footprints are point-sampled (ss = 1)


class PlacedTag(NamedTuple):
    """A 36h11 tag in the world: id, black-border edge length [m], pose."""

    tag_id: int
    size: float
    transform_tag_to_world: np.ndarray


class Surface(NamedTuple):
    """A flat uniformly lit rectangle (a pillar face) centred on its frame origin.

    ``width`` along its x, ``height`` along its y [m]; z is the outward normal.
    """

    width: float
    height: float
    transform_surface_to_world: np.ndarray


_FACE_NORMALS = {
    "+x": np.array([1.0, 0.0, 0.0]),
    "-x": np.array([-1.0, 0.0, 0.0]),
    "+y": np.array([0.0, 1.0, 0.0]),
    "-y": np.array([0.0, -1.0, 0.0]),
}


def _face_frame(pillar: Pillar, face: str) -> tuple[np.ndarray, float]:
    """Rotation of a face frame (x right, y up, z outward) and the face's width [m]."""
    if face not in _FACE_NORMALS:
        raise ConfigError(
            f"pillar {pillar.name!r}: unknown face {face!r}; choose one of {list(_FACE_NORMALS)}"
        )
    z = _FACE_NORMALS[face]
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    width = float(pillar.size[1] if face in ("+x", "-x") else pillar.size[0])
    return np.column_stack([x, y, z]), width


def _face_centre(pillar: Pillar, face: str, z: float) -> np.ndarray:
    half_depth = 0.5 * float(pillar.size[0] if face in ("+x", "-x") else pillar.size[1])
    centre = np.array([pillar.position[0], pillar.position[1], z], dtype=float)
    return centre + half_depth * _FACE_NORMALS[face]


def tag_transforms_for_pillar(pillar: Pillar) -> list[PlacedTag]:
    """Poses of the pillar's AprilTags on its faces.

    A tag on face ``+x`` lies in the plane ``x = position_x + size_x / 2``
    facing +x (outward), centre at z = ``height``, shifted by ``offset`` along
    the tag's own x axis (to the right as seen from outside). Its axes are
    z = outward normal, y = world up, x = y cross z.

    Raises:
        ConfigError: unknown face, or a tag that does not fit on its face.
    """
    placed = []
    for tag in pillar.tags:
        rotation, width = _face_frame(pillar, tag.face)
        half = 0.5 * tag.size
        if tag.size <= 0.0 or abs(tag.offset) + half > 0.5 * width + 1e-9:
            raise ConfigError(
                f"pillar {pillar.name!r} tag {tag.tag_id}: size {tag.size} m at offset "
                f"{tag.offset} m does not fit on face {tag.face} ({width} m wide)"
            )
        if not (pillar.z_bottom <= tag.height - half and tag.height + half <= pillar.z_top):
            raise ConfigError(
                f"pillar {pillar.name!r} tag {tag.tag_id}: height {tag.height} m +- {half} m "
                f"is outside the pillar [{pillar.z_bottom}, {pillar.z_top}] m"
            )
        T = np.eye(4)
        T[:3, :3] = rotation
        T[:3, 3] = _face_centre(pillar, tag.face, tag.height) + tag.offset * rotation[:, 0]
        placed.append(PlacedTag(int(tag.tag_id), float(tag.size), T))
    return placed


def pillar_surfaces(pillar: Pillar) -> list[Surface]:
    """The four side faces of a pillar, each facing outward."""
    z_mid = 0.5 * (pillar.z_bottom + pillar.z_top)
    out = []
    for face in _FACE_NORMALS:
        rotation, width = _face_frame(pillar, face)
        T = np.eye(4)
        T[:3, :3] = rotation
        T[:3, 3] = _face_centre(pillar, face, z_mid)
        out.append(Surface(width, pillar.z_top - pillar.z_bottom, T))
    return out


def _clip_near(points: np.ndarray, near: float) -> np.ndarray:
    """Clip a convex polygon (N, 3) in the camera frame to z >= near (Sutherland-Hodgman)."""
    out = []
    for i in range(len(points)):
        a, b = points[i], points[(i + 1) % len(points)]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out).reshape(-1, 3)


@dataclass(frozen=True, eq=False)
class TagRenderer:
    """Renders a grey camera image of tags and pillar faces.

    Attributes:
        intrinsics: camera intrinsics (image size and projection).
        tags: the tags to draw.
        surfaces: flat faces drawn behind the tags (e.g. :func:`pillar_surfaces`).
        background_level: mean grey of the background [0..255].
        surface_level: grey of the surfaces [0..255].
        black_level, white_level: grey of the tag's black cells and of its
            white cells and quiet zone [0..255].
        quiet_zone_cells: width of the white margin around the black border [cells].
        blur_sigma: Gaussian optical blur [px] (0: none).
        noise_sigma: Gaussian sensor noise [grey levels], added when
            :meth:`render` gets an rng.
        near: near clipping distance [m].
    """

    intrinsics: CameraIntrinsics
    tags: tuple[PlacedTag, ...] | list[PlacedTag]
    surfaces: tuple[Surface, ...] | list[Surface] = ()
    background_level: float = 110.0
    surface_level: float = 185.0
    black_level: float = 25.0
    white_level: float = 230.0
    quiet_zone_cells: int = 1
    blur_sigma: float = 0.6
    noise_sigma: float = 2.0
    near: float = 0.02
    _textures: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        tags = tuple(PlacedTag(int(t[0]), float(t[1]), np.asarray(t[2], float)) for t in self.tags)
        for tag in tags:
            if not 0 <= tag.tag_id < 587:
                raise ConfigError(f"tag id {tag.tag_id} is not in tag36h11 (0..586)")
            if not tag.size > 0.0:
                raise ConfigError(f"tag {tag.tag_id}: size must be positive, got {tag.size} m")
            if tag.transform_tag_to_world.shape != (4, 4):
                raise ConfigError(f"tag {tag.tag_id}: transform must be 4x4")
        object.__setattr__(self, "tags", tags)
        object.__setattr__(self, "surfaces", tuple(self.surfaces))
        for name in ("blur_sigma", "noise_sigma", "near"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.quiet_zone_cells < 0:
            raise ConfigError(f"quiet_zone_cells must be >= 0, got {self.quiet_zone_cells}")

    @cached_property
    def _dictionary(self):
        return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)

    @cached_property
    def _background(self) -> np.ndarray:
        """Fixed mid-grey background: a vertical gradient and a faint low-frequency texture."""
        h, w = self.intrinsics.height, self.intrinsics.width
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        return (
            self.background_level
            + 20.0 * (0.5 - v / h)
            + 6.0 * np.sin(2.0 * np.pi * u / 97.0) * np.sin(2.0 * np.pi * v / 61.0)
        ).astype(np.float32)

    @cached_property
    def _rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Per pixel, the x and y of ``K^-1 (u, v, 1)`` (the ray with unit z), (H, W) each."""
        K = self.intrinsics
        v, u = np.mgrid[0 : K.height, 0 : K.width].astype(np.float32)
        return (u - np.float32(K.cx)) / np.float32(K.fx), (v - np.float32(K.cy)) / np.float32(K.fy)

    def _texture(self, tag_id: int, cell_px: int) -> np.ndarray:
        key = (tag_id, cell_px)
        if key not in self._textures:
            marker = cv2.aruco.generateImageMarker(
                self._dictionary, tag_id, _TAG_CELLS * cell_px, borderBits=1
            )
            q = self.quiet_zone_cells * cell_px
            marker = cv2.copyMakeBorder(marker, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
            scale = (self.white_level - self.black_level) / 255.0
            self._textures[key] = (self.black_level + scale * marker).astype(np.float32)
        return self._textures[key]

    def _project(self, points_in_camera: np.ndarray) -> np.ndarray:
        K = self.intrinsics
        z = points_in_camera[:, 2]
        return np.column_stack(
            [
                K.fx * points_in_camera[:, 0] / z + K.cx,
                K.fy * points_in_camera[:, 1] / z + K.cy,
            ]
        )

    def _roi(self, pixels: np.ndarray) -> tuple[int, int, int, int] | None:
        """Integer box (u0, v0, u1, v1), exclusive ends, covering ``pixels``, clipped."""
        K = self.intrinsics
        u0 = max(int(math.floor(pixels[:, 0].min())) - 1, 0)
        v0 = max(int(math.floor(pixels[:, 1].min())) - 1, 0)
        u1 = min(int(math.ceil(pixels[:, 0].max())) + 2, K.width)
        v1 = min(int(math.ceil(pixels[:, 1].max())) + 2, K.height)
        return None if u0 >= u1 or v0 >= v1 else (u0, v0, u1, v1)

    def _plane_depth(self, R: np.ndarray, t: np.ndarray, roi) -> np.ndarray:
        u0, v0, u1, v1 = roi
        n = R[:, 2]
        ray_x, ray_y = self._rays
        n_dot_ray = n[0] * ray_x[v0:v1, u0:u1] + n[1] * ray_y[v0:v1, u0:u1] + n[2]
        return np.float32(n @ t) / n_dot_ray

    def tag_corners_in_image(self, tag: PlacedTag, transform_camera_to_world) -> np.ndarray:
        """Ideal (undistorted) pixel positions of a tag's black-border corners, (4, 2) [px].

        In aruco's order: top-left, top-right, bottom-right, bottom-left of the tag.
        """
        T = np.linalg.inv(np.asarray(transform_camera_to_world, float)) @ tag.transform_tag_to_world
        h = 0.5 * tag.size
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        return self._project(local @ T[:3, :3].T + T[:3, 3])

    def render(
        self, transform_camera_to_world: np.ndarray, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """Render the view of a camera.

        Args:
            transform_camera_to_world: 4x4 pose of the optical camera frame
                (x right, y down, z forward) in world.
            rng: source of sensor noise; None renders without noise. The
                image is a deterministic function of the pose and the rng state.

        Returns:
            (height, width) uint8 grey image.
        """
        T_cw = np.asarray(transform_camera_to_world, dtype=float)
        if T_cw.shape != (4, 4):
            raise ConfigError(f"transform_camera_to_world must be 4x4, got shape {T_cw.shape}")
        transform_world_to_camera = np.linalg.inv(T_cw)
        image = self._background.copy()
        zbuf = np.full(image.shape, np.inf, dtype=np.float32)
        for surface in self.surfaces:
            T = transform_world_to_camera @ surface.transform_surface_to_world
            self._draw_surface(image, zbuf, surface, T[:3, :3], T[:3, 3])
        for tag in self.tags:
            T = transform_world_to_camera @ tag.transform_tag_to_world
            self._draw_tag(image, zbuf, tag, T[:3, :3], T[:3, 3])
        if self.intrinsics.has_distortion:
            image = cv2.remap(image, *self._distortion_maps, cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)
        if self.blur_sigma > 0.0:
            image = cv2.GaussianBlur(image, (0, 0), self.blur_sigma)
        if rng is not None and self.noise_sigma > 0.0:
            noise = rng.standard_normal(image.shape, dtype=np.float32)
            image = image + np.float32(self.noise_sigma) * noise
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)

    def _draw_surface(self, image, zbuf, surface: Surface, R, t) -> None:
        if float(R[:, 2] @ t) >= 0.0:  # back face (camera behind the plane)
            return
        hw, hh = 0.5 * surface.width, 0.5 * surface.height
        local = np.array([[-hw, hh, 0.0], [hw, hh, 0.0], [hw, -hh, 0.0], [-hw, -hh, 0.0]])
        polygon = _clip_near(local @ R.T + t, self.near)
        if len(polygon) < 3:
            return
        pixels = self._project(polygon)
        roi = self._roi(pixels)
        if roi is None:
            return
        u0, v0, u1, v1 = roi
        mask = np.zeros((v1 - v0, u1 - u0), np.uint8)
        shifted = np.rint((pixels - [u0, v0]) * 16).astype(np.int32)
        cv2.fillPoly(mask, [shifted], 1, lineType=cv2.LINE_8, shift=4)
        depth = self._plane_depth(R, t, roi)
        write = (mask > 0) & (depth < zbuf[v0:v1, u0:u1])
        image[v0:v1, u0:u1][write] = self.surface_level
        zbuf[v0:v1, u0:u1][write] = depth[write]

    def _draw_tag(self, image, zbuf, tag: PlacedTag, R, t) -> None:
        if float(R[:, 2] @ t) >= 0.0:  # back face
            return
        cells = _TAG_CELLS + 2 * self.quiet_zone_cells
        side = tag.size * cells / _TAG_CELLS  # textured square incl. quiet zone [m]
        h = 0.5 * side
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        corners = local @ R.T + t
        if np.any(corners[:, 2] < self.near):  # partly behind the camera: skip
            return
        pixels = self._project(corners)
        roi = self._roi(pixels)
        if roi is None:
            return
        u0, v0, u1, v1 = roi
        w, h_px = u1 - u0, v1 - v0
        # Area sampling: warp at ss x ss samples per pixel and average them.
        # Point sampling would lock the cell edges to the pixel grid and bias
        # sub-pixel corners by up to ~0.3 px.
        ss = _SUPERSAMPLING if w * h_px <= _SUPERSAMPLED_AREA_PX else 1
        # One texel per sample along the longest edge: bilinear interpolation
        # of the binary texture then ramps over one sample, which is the
        # sample's own area coverage, and the ss x ss mean is the pixel's.
        edge_px = float(np.max(np.linalg.norm(pixels - np.roll(pixels, 1, axis=0), axis=1)))
        cell_px = int(np.clip(round(ss * edge_px / cells), 1, 64))
        texture = self._texture(tag.tag_id, cell_px)
        n_px = texture.shape[0]
        # A: texture pixel (a, b) -> plane (x, y) [m]; pixel centres at integers.
        A = np.array(
            [
                [side / n_px, 0.0, side * (0.5 / n_px - 0.5)],
                [0.0, -side / n_px, side * (0.5 - 0.5 / n_px)],
                [0.0, 0.0, 1.0],
            ]
        )
        # S: image pixel (u, v) -> supersampled ROI sample (ss (u - u0 + 1/2) - 1/2, ...).
        S = np.array(
            [
                [ss, 0.0, ss * (0.5 - u0) - 0.5],
                [0.0, ss, ss * (0.5 - v0) - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        H = S @ self.intrinsics.camera_matrix @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
        warped = cv2.warpPerspective(
            texture,
            H,
            (ss * w, ss * h_px),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float("nan"),
        )
        inside = ~np.isnan(warped)
        if ss > 1:  # INTER_AREA at an integer factor is the exact block mean
            coverage = cv2.resize(
                inside.astype(np.float32), (w, h_px), interpolation=cv2.INTER_AREA
            )
            mean = cv2.resize(
                np.where(inside, warped, 0.0).astype(np.float32),
                (w, h_px),
                interpolation=cv2.INTER_AREA,
            )
        else:
            coverage = inside.astype(np.float32)
            mean = np.where(inside, warped, 0.0)
        value = mean / np.maximum(coverage, 1e-6)
        depth = self._plane_depth(R, t, roi)
        # The tag is printed on its face: it wins depth ties against that face.
        region = image[v0:v1, u0:u1]
        zregion = zbuf[v0:v1, u0:u1]
        write = (coverage > 0.0) & (depth < zregion + 1e-3)
        region[write] = (coverage * value + (1.0 - coverage) * region)[write]
        zregion[write & (coverage >= 0.5)] = depth[write & (coverage >= 0.5)]

    @cached_property
    def _distortion_maps(self) -> tuple[np.ndarray, np.ndarray]:
        """For every distorted pixel, where it lies in the ideal pinhole image."""
        K = self.intrinsics
        v, u = np.mgrid[0 : K.height, 0 : K.width].astype(np.float64)
        pixels = np.column_stack([u.ravel(), v.ravel()]).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(
            pixels,
            K.camera_matrix,
            K.dist_coeffs,
            R=None,
            P=K.camera_matrix,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-6),
        ).reshape(K.height, K.width, 2)
        return ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32)


def sample_camera_views(
    rng: np.random.Generator,
    transform_target_to_world: np.ndarray,
    count: int,
    distance_range: tuple[float, float] = (0.5, 3.0),
    max_view_angle: float = math.radians(60.0),
    max_off_axis: float = math.radians(8.0),
    max_roll: float = math.radians(20.0),
) -> list[np.ndarray]:
    """Random optical-camera poses that look at a planar target (a tag) from its front.

    The camera centre lies at a distance uniform in ``distance_range`` from
    the target origin, in a direction uniform over the cone of half-angle
    ``max_view_angle`` about the target's z (normal). The optical axis points
    at the target origin, tilted by up to ``max_off_axis`` so the target is
    not always centred; the image "up" follows the target's y, rolled by up
    to ``max_roll`` about the optical axis.

    Args:
        rng: random source (all randomness comes from it).
        transform_target_to_world: 4x4 target pose.
        count: number of poses.
        distance_range: (min, max) distance [m].
        max_view_angle, max_off_axis, max_roll: [rad].

    Returns:
        ``count`` 4x4 ``transform_camera_to_world`` (optical frame).
    """
    T_t = np.asarray(transform_target_to_world, dtype=float)
    R_t, origin = T_t[:3, :3], T_t[:3, 3]
    views = []
    for _ in range(count):
        cos_theta = rng.uniform(math.cos(max_view_angle), 1.0)
        sin_theta = math.sqrt(max(0.0, 1.0 - cos_theta * cos_theta))
        phi = rng.uniform(0.0, 2.0 * math.pi)
        direction = R_t @ np.array(
            [sin_theta * math.cos(phi), sin_theta * math.sin(phi), cos_theta]
        )
        position = origin + rng.uniform(*distance_range) * direction
        z = -direction
        y = -R_t[:, 1] - (-R_t[:, 1] @ z) * z
        if np.linalg.norm(y) < 1e-6:  # looking along the target's y: any "up" will do
            y = np.cross(z, R_t[:, 0])
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        R_c = np.column_stack([x, y, z])
        roll = rng.uniform(-max_roll, max_roll)
        tilt_axis_angle = rng.uniform(0.0, 2.0 * math.pi)
        tilt = rng.uniform(0.0, max_off_axis)
        R_c = R_c @ _axis_rotation(np.array([0.0, 0.0, 1.0]), roll)
        axis = np.array([math.cos(tilt_axis_angle), math.sin(tilt_axis_angle), 0.0])
        R_c = R_c @ _axis_rotation(axis, tilt)
        T = np.eye(4)
        T[:3, :3] = R_c
        T[:3, 3] = position
        views.append(T)
    return views


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(axis, float) * angle)[0]
