"""AprilTag detection + pose per 960 x 720 frame, per corner refinement, with accuracy.

Frames come from :class:`sim.camera.TagRenderer` (Tello EDU intrinsics, one
0.15 m tag36h11, blur 0.6 px, noise 2 grey levels) seen from seeded random
poses at 0.5-3 m and up to 60 deg off the tag normal. Each row times
``TagDetector.detect`` (aruco detection, refinement, IPPE pose, checks) on
those frames, rendering excluded, and notes the median translation and
rotation errors of the accepted poses against the rendered truth; the
accuracy rows carry the same numbers as values. The guidance loop runs at
20-30 Hz, so the default refinement must fit in ~33 ms per frame.
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.timing import row, time_calls
from drone.apriltag import Refinement, TagDetector
from drone.camera_model import tello_edu_intrinsics
from sim.camera import PlacedTag, TagRenderer, sample_camera_views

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


def run(quick: bool = False) -> list[dict]:
    count = 8 if quick else 40
    intrinsics, frames, truths = _frames(count)
    rows = []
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
        print(r)
