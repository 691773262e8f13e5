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
pixel centres at integers), over the tag's bounding box only. Faces and tags
facing away, behind the near plane or outside the image are culled before any
pixel work. Occlusion is painter's order: for each pair of polygons whose
outlines overlap, the plane depths ``z = (n . t) / (n . K^-1 (u, v, 1))`` on
one ray through the overlap say which is drawn over the other.
Distortion, when the intrinsics have some, is applied afterwards by
resampling the ideal image at the undistorted position of every pixel. Sensor
noise comes from a :class:`NoiseBank` drawn once per camera. Cost and the
measurements behind the defaults: docs/apriltag.md.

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
    "NoiseBank",
    "PlacedTag",
    "Surface",
    "TagRenderer",
    "pillar_surfaces",
    "sample_camera_views",
    "tag_transforms_for_pillar",
]

_TAG_CELLS = 8  # 6 x 6 data bits + a 1-cell black border
_SUPERSAMPLING = 2  # samples per pixel along each axis when drawing a tag (measured: docs)
_FINE_CELL_PX = 3.0  # tags with narrower cells [px] are sampled twice as finely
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


class NoiseBank:
    """Sensor noise for one camera, drawn once and reused frame after frame.

    At construction the bank draws ``count`` Gaussian images of
    ``(height + pad) x (width + pad)`` samples, each ``sigma`` grey levels,
    from ``rng``; :meth:`next` then draws one bank index and a ``(dy, dx)``
    offset in ``[0, pad]`` from the same ``rng`` and returns that crop (a
    view, no copy). One generator therefore gives one sequence of noise
    images: same seed, same frames. Each pixel's noise is N(0, sigma^2); two
    frames share a noise pattern (shifted) only when they pick the same bank
    image, about ``1 / count`` of frame pairs, and the same pattern at the
    same place once in ``count (pad + 1)^2``.

    Args:
        rng: the camera's noise stream (drawn from here on).
        shape: ``(height, width)`` of the images [px].
        sigma: noise standard deviation [grey levels].
        count: images in the bank.
        pad: extra rows and columns of each image (the range of the offset) [px].
    """

    def __init__(
        self,
        rng: np.random.Generator,
        shape: tuple[int, int],
        sigma: float,
        count: int = 4,
        pad: int = 16,
    ) -> None:
        if count < 1 or pad < 0:
            raise ConfigError(f"NoiseBank needs count >= 1 and pad >= 0, got {count}, {pad}")
        self.rng = rng
        self.shape = (int(shape[0]), int(shape[1]))
        self.sigma = float(sigma)
        self.pad = int(pad)
        h, w = self.shape
        self.images = rng.standard_normal((count, h + pad, w + pad), dtype=np.float32)
        self.images *= np.float32(sigma)

    def next(self) -> np.ndarray:
        """The next (height, width) float32 noise image [grey levels] (a view into the bank)."""
        k, dy, dx = self.rng.integers(0, (len(self.images), self.pad + 1, self.pad + 1))
        h, w = self.shape
        return self.images[k, dy : dy + h, dx : dx + w]


class _Planar(NamedTuple):
    """A visible plane polygon of one frame: a surface or a tag, in painter's terms."""

    tag: PlacedTag | None  # None: a surface
    level: float  # grey of a surface
    R: np.ndarray  # plane -> camera rotation
    t: np.ndarray  # plane origin in camera [m]
    polygon: np.ndarray  # (N, 2) float32 [px], convex, clipped to the image
    corners: np.ndarray  # (4, 2) [px] of the whole (tag: textured square incl. quiet zone)
    side: float  # tag: textured square edge [m]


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
            :meth:`render` gets a noise source.
        near: near clipping distance [m].
        supersampling: samples per pixel along each axis when a tag is warped
            (area sampling; 1: point sampling); doubled for tags whose
            narrowest cell is under 3 px, 1 for footprints over 300 000 px.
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
    supersampling: int = _SUPERSAMPLING
    _textures: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _counters: dict = field(default_factory=dict, init=False, repr=False, compare=False)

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
        if not (int(self.supersampling) == self.supersampling and 1 <= self.supersampling <= 8):
            raise ConfigError(f"supersampling must be a whole 1..8, got {self.supersampling}")
        object.__setattr__(self, "supersampling", int(self.supersampling))
        self._counters.update(frames=0, tag_warps=0, tag_warp_samples=0)

    @property
    def tag_warps(self) -> int:
        """Tag warps (``cv2.warpPerspective`` calls) since construction; culled tags cost none."""
        return self._counters["tag_warps"]

    @property
    def tag_warp_samples(self) -> int:
        """Samples those warps computed (ss^2 per pixel of each tag's bounding box)."""
        return self._counters["tag_warp_samples"]

    @property
    def frames(self) -> int:
        """Frames rendered since construction."""
        return self._counters["frames"]

    def noise_bank(self, rng: np.random.Generator, count: int = 4, pad: int = 16) -> NoiseBank:
        """A :class:`NoiseBank` of this camera's size and ``noise_sigma``, drawn from ``rng``."""
        shape = (self.intrinsics.height, self.intrinsics.width)
        return NoiseBank(rng, shape, self.noise_sigma, count, pad)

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
    def _image_rect(self) -> np.ndarray:
        """The image's outline [px] (pixel centres at integers), for clipping polygons."""
        w, h = self.intrinsics.width - 0.5, self.intrinsics.height - 0.5
        return np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]], np.float32)

    def _texture(self, tag_id: int, cell_px: int) -> np.ndarray:
        """The tag with its quiet zone, (n, n) float32 grey levels."""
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

    def tag_corners_in_image(self, tag: PlacedTag, transform_camera_to_world) -> np.ndarray:
        """Ideal (undistorted) pixel positions of a tag's black-border corners, (4, 2) [px].

        In aruco's order: top-left, top-right, bottom-right, bottom-left of the tag.
        """
        T = np.linalg.inv(np.asarray(transform_camera_to_world, float)) @ tag.transform_tag_to_world
        h = 0.5 * tag.size
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        return self._project(local @ T[:3, :3].T + T[:3, 3])

    def render(
        self,
        transform_camera_to_world: np.ndarray,
        noise: NoiseBank | np.random.Generator | None = None,
    ) -> np.ndarray:
        """Render the view of a camera.

        Args:
            transform_camera_to_world: 4x4 pose of the optical camera frame
                (x right, y down, z forward) in world.
            noise: sensor noise: a :class:`NoiseBank` (cheap: one crop of a
                pre-drawn bank per frame; how the simulated drones' cameras
                run), a generator (a fresh Gaussian image per frame, the
                reference), or None (no noise). The image is a deterministic
                function of the pose and the noise source's state.

        Returns:
            (height, width) uint8 grey image.
        """
        T_cw = np.asarray(transform_camera_to_world, dtype=float)
        if T_cw.shape != (4, 4):
            raise ConfigError(f"transform_camera_to_world must be 4x4, got shape {T_cw.shape}")
        self._counters["frames"] += 1
        transform_world_to_camera = np.linalg.inv(T_cw)
        image = self._background.copy()
        for item in self._painter_order(self._visible(transform_world_to_camera)):
            if item.tag is None:
                shifted = np.rint(item.polygon * 16.0).astype(np.int32)
                cv2.fillPoly(image, [shifted], item.level, lineType=cv2.LINE_8, shift=4)
            else:
                self._draw_tag(image, item)
        if self.intrinsics.has_distortion:
            image = cv2.remap(image, *self._distortion_maps, cv2.INTER_LINEAR, cv2.BORDER_REPLICATE)
        if self.blur_sigma > 0.0:
            image = cv2.GaussianBlur(image, (0, 0), self.blur_sigma)
        if noise is None or self.noise_sigma == 0.0:
            return np.clip(np.rint(image), 0, 255).astype(np.uint8)
        if isinstance(noise, NoiseBank):
            if noise.shape != image.shape or noise.sigma != self.noise_sigma:
                raise ConfigError(
                    f"noise bank is {noise.shape} px at {noise.sigma} grey levels, the camera "
                    f"{image.shape} px at {self.noise_sigma}; make it with noise_bank()"
                )
            sample = noise.next()
        else:
            sample = np.float32(self.noise_sigma) * noise.standard_normal(image.shape, np.float32)
        return cv2.add(image, sample, dtype=cv2.CV_8U)  # rounds and saturates

    # ------------------------------------------------------------------ visibility
    def _clip_to_image(self, pixels: np.ndarray) -> np.ndarray | None:
        """The part of a convex polygon [px] inside the image, or None when none is."""
        polygon = np.ascontiguousarray(pixels, dtype=np.float32)
        lo, hi = polygon.min(axis=0), polygon.max(axis=0)
        rect = self._image_rect
        if lo[0] > rect[2, 0] or lo[1] > rect[2, 1] or hi[0] < rect[0, 0] or hi[1] < rect[0, 1]:
            return None
        if (
            lo[0] >= rect[0, 0]
            and lo[1] >= rect[0, 1]
            and hi[0] <= rect[2, 0]
            and hi[1] <= rect[2, 1]
        ):
            return polygon
        area, clipped = cv2.intersectConvexConvex(polygon, rect)
        if area <= 1e-6 or clipped is None:
            return None
        return clipped.reshape(-1, 2)

    def _visible(self, transform_world_to_camera: np.ndarray) -> list[_Planar]:
        """Surfaces and tags facing the camera, in front of it and in the image (culling)."""
        items = []
        for surface in self.surfaces:
            T = transform_world_to_camera @ surface.transform_surface_to_world
            R, t = T[:3, :3], T[:3, 3]
            if float(R[:, 2] @ t) >= 0.0:  # back face (camera behind the plane)
                continue
            hw, hh = 0.5 * surface.width, 0.5 * surface.height
            local = np.array([[-hw, hh, 0.0], [hw, hh, 0.0], [hw, -hh, 0.0], [-hw, -hh, 0.0]])
            polygon = _clip_near(local @ R.T + t, self.near)
            if len(polygon) < 3:
                continue
            pixels = self._project(polygon)
            clipped = self._clip_to_image(pixels)
            if clipped is not None:
                items.append(_Planar(None, self.surface_level, R, t, clipped, pixels, 0.0))
        cells = _TAG_CELLS + 2 * self.quiet_zone_cells
        for tag in self.tags:
            T = transform_world_to_camera @ tag.transform_tag_to_world
            R, t = T[:3, :3], T[:3, 3]
            if float(R[:, 2] @ t) >= 0.0:  # back face
                continue
            side = tag.size * cells / _TAG_CELLS  # textured square incl. quiet zone [m]
            h = 0.5 * side
            local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
            corners = local @ R.T + t
            if np.any(corners[:, 2] < self.near):  # partly behind the camera: skip
                continue
            pixels = self._project(corners)
            clipped = self._clip_to_image(pixels)
            if clipped is not None:
                items.append(_Planar(tag, 0.0, R, t, clipped, pixels, side))
        return items

    def _depth_at(self, item: _Planar, pixel: np.ndarray) -> float:
        """Depth (optical z) of the item's plane on the ray through ``pixel`` [m]."""
        K = self.intrinsics
        ray = np.array([(pixel[0] - K.cx) / K.fx, (pixel[1] - K.cy) / K.fy, 1.0])
        n = item.R[:, 2]
        return float(n @ item.t) / float(n @ ray)

    def _painter_order(self, items: list[_Planar]) -> list[_Planar]:
        """Back to front, from the depth order of each pair whose outlines overlap.

        Two convex plane polygons that do not cross in space keep one depth
        order over the whole of their overlap, so one depth comparison on a
        ray through the overlap decides which is drawn over the other. A tag
        wins the tie against the face it is printed on (1 mm). The order is a
        topological sort of these pairs; a cycle (three or more polygons
        overlapping each other in turn, impossible for disjoint convex
        pillars) is broken by the polygons' mean depth.
        """
        n = len(items)
        if n <= 1:
            return items
        behind: list[set[int]] = [set() for _ in range(n)]  # behind[i]: drawn before i
        boxes = [(p.polygon.min(axis=0), p.polygon.max(axis=0)) for p in items]
        for i in range(n):
            for j in range(i + 1, n):
                (lo_i, hi_i), (lo_j, hi_j) = boxes[i], boxes[j]
                if np.any(lo_i >= hi_j) or np.any(lo_j >= hi_i):
                    continue
                area, overlap = cv2.intersectConvexConvex(items[i].polygon, items[j].polygon)
                if area <= 1e-3 or overlap is None:
                    continue
                centre = overlap.reshape(-1, 2).mean(axis=0)
                zi, zj = self._depth_at(items[i], centre), self._depth_at(items[j], centre)
                bias_i = 1e-3 if items[i].tag is not None else 0.0
                bias_j = 1e-3 if items[j].tag is not None else 0.0
                if zi - bias_i < zj - bias_j:
                    behind[i].add(j)
                else:
                    behind[j].add(i)
        order, done = [], [False] * n
        while len(order) < n:
            ready = [i for i in range(n) if not done[i] and all(done[j] for j in behind[i])]
            if not ready:  # a cycle: take the farthest remaining polygon
                ready = [max((i for i in range(n) if not done[i]), key=lambda i: items[i].t[2])]
            for i in ready:
                done[i] = True
                order.append(items[i])
        return order

    # ------------------------------------------------------------------ drawing
    def _draw_tag(self, image: np.ndarray, item: _Planar) -> None:
        """Warp the tag's texture into its bounding box only, area-sampled."""
        K = self.intrinsics
        lo, hi = item.polygon.min(axis=0), item.polygon.max(axis=0)
        u0, v0 = max(int(math.floor(lo[0])), 0), max(int(math.floor(lo[1])), 0)
        u1, v1 = min(int(math.ceil(hi[0])) + 1, K.width), min(int(math.ceil(hi[1])) + 1, K.height)
        if u0 >= u1 or v0 >= v1:
            return
        w, h_px = u1 - u0, v1 - v0
        # Area sampling: warp at ss x ss samples per pixel and average them.
        # Point sampling would lock the cell edges to the pixel grid and bias
        # sub-pixel corners by up to ~0.3 px.
        # Supersample where it matters: twice as finely where a cell is narrower
        # than _FINE_CELL_PX (far or oblique tags, few pixels to warp), not at
        # all above _SUPERSAMPLED_AREA_PX.
        cells = _TAG_CELLS + 2 * self.quiet_zone_cells
        pixels = item.corners
        edges_px = np.linalg.norm(pixels - np.roll(pixels, 1, axis=0), axis=1)
        ss = self.supersampling
        narrowest_px = cv2.contourArea(pixels.astype(np.float32)) / float(np.max(edges_px))
        if narrowest_px / cells < _FINE_CELL_PX:
            ss = min(2 * ss, 8)
        if w * h_px > _SUPERSAMPLED_AREA_PX:
            ss = 1
        # One texel per sample along the longest edge: bilinear interpolation
        # of the binary texture then ramps over one sample, which is the
        # sample's own area coverage, and the ss x ss mean is the pixel's.
        edge_px = float(np.max(edges_px))
        cell_px = int(np.clip(round(ss * edge_px / cells), 1, 64))
        texture = self._texture(item.tag.tag_id, cell_px)
        n_px, side = texture.shape[0], item.side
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
        H = S @ K.camera_matrix @ np.column_stack([item.R[:, 0], item.R[:, 1], item.t]) @ A
        region = image[v0:v1, u0:u1]
        # The samples start as the pixels under them; the warp overwrites the
        # ones on the tag (BORDER_TRANSPARENT) and the block mean blends them.
        if ss > 1:
            samples = cv2.resize(region, (ss * w, ss * h_px), interpolation=cv2.INTER_NEAREST)
        else:
            samples = region.copy()
        cv2.warpPerspective(
            texture,
            H,
            (ss * w, ss * h_px),
            dst=samples,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_TRANSPARENT,
        )
        self._counters["tag_warps"] += 1
        self._counters["tag_warp_samples"] += ss * w * ss * h_px
        if ss > 1:  # INTER_AREA at an integer factor is the exact block mean
            samples = cv2.resize(samples, (w, h_px), interpolation=cv2.INTER_AREA)
        region[...] = samples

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
