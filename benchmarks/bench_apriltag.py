"""AprilTag detection + pose per 960 x 720 frame, per corner refinement, with accuracy.

Frames come from :class:`sim.camera.TagRenderer` (Tello EDU intrinsics, one
0.15 m tag36h11, blur 0.6 px, noise 2 grey levels) seen from seeded random
poses at 0.5-3 m and up to 60 deg off the tag normal. Each row times
``TagDetector.detect`` (aruco detection, refinement, IPPE pose, checks) on
those frames, rendering excluded, and notes the median translation and
rotation errors of the accepted poses against the rendered truth; the
accuracy rows carry the same numbers as values. The guidance loop runs at
20-30 Hz, so the default refinement must fit in ~33 ms per frame.

The guidance-camera rows (:func:`guidance_camera_rows`) choose the drones'
camera: a 0.12 m tag on a pillar face (the ``flying_anchors`` scene) seen from
0.4-2 m, rendered at 480 x 360, 320 x 240 and 240 x 180 as the drones' cameras
render it (noise from a :class:`sim.camera.NoiseBank`), with the render cost,
the detection cost, how often the tag is found and given a pose, and the pose
error against the rendered truth (docs/apriltag.md, "Camera resolution and rate").
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.timing import row, time_calls
from cubix_mission.environment import AprilTagPlacement, Pillar
from drone.apriltag import Refinement, TagDetector
from drone.camera_model import GUIDANCE_CAMERA_SCALE, tello_edu_intrinsics
from sim.camera import (
    PlacedTag,
    TagRenderer,
    pillar_surfaces,
    sample_camera_views,
    tag_transforms_for_pillar,
)

TAG_SIZE = 0.15  # [m]
FRAME_BUDGET_US = 33_000.0  # 30 Hz guidance


def _frames(count: int, seed: int = 7):
    intrinsics = tello_edu_intrinsics()
    transform_tag_to_world = np.eye(4)
    rng = np.random.default_rng(seed)
    renderer = TagRenderer(intrinsics, [PlacedTag(5, TAG_SIZE, transform_tag_to_world)])
    views = sample_camera_views(rng, transform_tag_to_world, count)
    frames = [renderer.render(view, rng) for view in views]
    truths = [np.linalg.inv(view) @ transform_tag_to_world for view in views]
    return intrinsics, frames, truths


def _accuracy(detector: TagDetector, frames, truths) -> tuple[float, float, float]:
    """Median translation error [m], median rotation error [deg], accepted fraction."""
    translation, rotation = [], []
    for frame, truth in zip(frames, truths, strict=True):
        good = [d for d in detector.detect(frame) if d.ok]
        if not good:
            continue
        T = good[0].transform_tag_to_camera
        translation.append(float(np.linalg.norm(T[:3, 3] - truth[:3, 3])))
        c = 0.5 * (np.trace(T[:3, :3].T @ truth[:3, :3]) - 1.0)
        rotation.append(math.degrees(math.acos(float(np.clip(c, -1.0, 1.0)))))
    if not translation:
        return math.nan, math.nan, 0.0
    return float(np.median(translation)), float(np.median(rotation)), len(translation) / len(frames)


def _errors(transform_tag_to_camera: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    T = transform_tag_to_camera
    c = 0.5 * (np.trace(T[:3, :3].T @ truth[:3, :3]) - 1.0)
    return float(np.linalg.norm(T[:3, 3] - truth[:3, 3])), math.degrees(
        math.acos(float(np.clip(c, -1.0, 1.0)))
    )


def guidance_camera_rows(count: int = 60, refinements=("edges", "subpix")) -> list[dict]:
    """Cost and accuracy per camera size for the flying anchors (module docstring)."""
    pillar = Pillar(
        "p",
        np.array([0.0, 1.4]),
        np.array([0.35, 0.70]),
        0.6,
        2.6,
        (AprilTagPlacement(0, "+x", 0.12, 1.77),),
    )
    (tag,) = tag_transforms_for_pillar(pillar)
    views = sample_camera_views(
        np.random.default_rng(5), tag.transform_tag_to_world, count, distance_range=(0.4, 2.0)
    )
    truths = [np.linalg.inv(v) @ tag.transform_tag_to_world for v in views]
    rows = []
    for scale in (0.5, GUIDANCE_CAMERA_SCALE, 0.25):
        intrinsics = tello_edu_intrinsics().scaled(scale)
        size = f"{intrinsics.width}x{intrinsics.height}"
        renderer = TagRenderer(intrinsics, [tag], pillar_surfaces(pillar))
        noise = renderer.noise_bank(np.random.default_rng(1))
        frames: list[np.ndarray] = []

        def render(i, renderer=renderer, noise=noise, frames=frames):
            frames.append(renderer.render(views[i], noise))

        render_us = time_calls(render, count, warmup=0)
        rows.append(row(f"guidance_camera_render_{size}", render_us, note="pillar face + tag"))
        for refinement in refinements:
            detector = TagDetector(intrinsics, 0.12, refinement=refinement)
            detect_us = time_calls(lambda i, d=detector, f=frames: d.detect(f[i]), count, warmup=0)
            found, t_err, r_err = 0, [], []
            for frame, truth in zip(frames, truths, strict=True):
                detections = detector.detect(frame)
                found += bool(detections)
                good = [d for d in detections if d.ok]
                if good:
                    t, r = _errors(good[0].transform_tag_to_camera, truth)
                    t_err.append(t)
                    r_err.append(r)
            note = (
                f"found {found / count:.0%}, pose {len(t_err) / count:.0%}, translation "
                f"median {np.median(t_err) * 1e3:.2f} mm p90 {np.percentile(t_err, 90) * 1e3:.1f}"
                f" mm, rotation median {np.median(r_err):.2f} deg, {count} views at 0.4-2 m"
            )
            rows.append(row(f"guidance_camera_detect_{refinement}_{size}", detect_us, note=note))
    return rows


def run(quick: bool = False) -> list[dict]:
    rows = guidance_camera_rows(12 if quick else 60)
    count = 8 if quick else 40
    intrinsics, frames, truths = _frames(count)
    for refinement in Refinement:
        detector = TagDetector(intrinsics, TAG_SIZE, refinement=refinement)
        slow = refinement is Refinement.APRILTAG
        repeats = 1 if (slow or quick) else 3
        samples = time_calls(
            lambda i, d=detector: d.detect(frames[i % count]),
            count * repeats,
            warmup=1 if slow else 5,
        )
        t_err, r_err, accepted = _accuracy(detector, frames, truths)
        label = f"apriltag_detect_pose_{refinement.value}_960x720"
        note = (
            f"median error {t_err * 100:.2f} cm / {r_err:.2f} deg, "
            f"{accepted:.0%} accepted, {count} frames at 0.5-3 m"
        )
        rows.append(row(label, samples, goal=f"< {FRAME_BUDGET_US:.0f} us (30 Hz)", note=note))
        rows.append(
            {
                "name": f"apriltag_translation_error_{refinement.value}",
                "value": t_err,
                "unit": "m",
                "goal": "< 0.02 m median",
                "note": f"{count} rendered frames, 0.5-3 m",
            }
        )
        rows.append(
            {
                "name": f"apriltag_rotation_error_{refinement.value}",
                "value": r_err,
                "unit": "deg",
                "goal": "< 2 deg median",
                "note": f"{count} rendered frames, 0.5-3 m",
            }
        )
    return rows


if __name__ == "__main__":
    for r in run(quick=False):
        if "median_us" in r:
            print(f"{r['name']:<42} median {r['median_us']:8.0f} us  {r['note']}")
        else:
            print(r)
