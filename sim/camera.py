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

This module holds :class:`TagRenderer` (drawing); the parts it builds on have
their own modules and are re-exported here: :mod:`sim.pillar_tags` (the tags
and faces of pillars), :mod:`sim.visibility` (culling and painter's order),
:mod:`sim.noise_bank` (:class:`NoiseBank`) and :mod:`sim.camera_views`
(:func:`sample_camera_views`, random test views).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from cubix_mission.errors import ConfigError
from drone.camera_model import CameraIntrinsics
from sim.camera_views import sample_camera_views
from sim.noise_bank import NoiseBank
from sim.pillar_tags import (
    TAG_CELLS,
    PlacedTag,
    Surface,
    pillar_surfaces,
    tag_transforms_for_pillar,
)
from sim.visibility import Planar, painter_order, project, visible_planars

__all__ = [
    "NoiseBank",
    "PlacedTag",
    "Surface",
    "TagRenderer",
    "pillar_surfaces",
    "sample_camera_views",
    "tag_transforms_for_pillar",
]

_SUPERSAMPLING = 2  # samples per pixel along each axis when drawing a tag (measured: docs)
_FINE_CELL_PX = 3.0  # tags with narrower cells [px] are sampled twice as finely
_SUPERSAMPLED_AREA_PX = 300_000  # larger tag footprints are point-sampled (ss = 1)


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
                self._dictionary, tag_id, TAG_CELLS * cell_px, borderBits=1
            )
            q = self.quiet_zone_cells * cell_px
            marker = cv2.copyMakeBorder(marker, q, q, q, q, cv2.BORDER_CONSTANT, value=255)
            scale = (self.white_level - self.black_level) / 255.0
            self._textures[key] = (self.black_level + scale * marker).astype(np.float32)
        return self._textures[key]

    def tag_corners_in_image(self, tag: PlacedTag, transform_camera_to_world) -> np.ndarray:
        """Ideal (undistorted) pixel positions of a tag's black-border corners, (4, 2) [px].

        In aruco's order: top-left, top-right, bottom-right, bottom-left of the tag.
        """
        T = np.linalg.inv(np.asarray(transform_camera_to_world, float)) @ tag.transform_tag_to_world
        h = 0.5 * tag.size
        local = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        return project(self.intrinsics, local @ T[:3, :3].T + T[:3, 3])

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
        visible = visible_planars(
            transform_world_to_camera,
            self.surfaces,
            self.tags,
            self.intrinsics,
            self._image_rect,
            near=self.near,
            surface_level=self.surface_level,
            quiet_zone_cells=self.quiet_zone_cells,
        )
        for item in painter_order(visible, self.intrinsics):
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

    # ------------------------------------------------------------------ drawing
    def _draw_tag(self, image: np.ndarray, item: Planar) -> None:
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
        cells = TAG_CELLS + 2 * self.quiet_zone_cells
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
