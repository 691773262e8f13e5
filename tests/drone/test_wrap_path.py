"""Wrap-path geometry: the offset curve, tangent corners, the winding prediction, plans."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cubix_mission.errors import ConfigError
from drone.wrap_path import OffsetCurve, Section, plan_unwrap, plan_wrap, winding_along

SECTION = Section.from_size([0.35, 0.70])
HX, HY = 0.175, 0.35


def test_offset_curve_keeps_its_clearance_and_perimeter():
    curve = OffsetCurve(SECTION, 0.45)
    assert curve.length == pytest.approx(4 * HX + 4 * HY + 2 * math.pi * 0.45)
    for s in np.linspace(-3.0, 2 * curve.length, 777):
        p, t = curve.point(s)
        assert SECTION.distance(p) == pytest.approx(0.45, abs=1e-9)
        assert np.linalg.norm(t) == pytest.approx(1.0)
        # counter-clockwise: the tangent turns the position vector positively
        assert p[0] * t[1] - p[1] * t[0] > 0.0
    for angle in np.linspace(-math.pi, math.pi, 37):
        p, _ = curve.point(curve.s_at_angle(angle))
        assert math.remainder(math.atan2(p[1], p[0]) - angle, 2 * math.pi) == pytest.approx(
            0.0, abs=2e-3
        )


def test_first_contact_is_the_corner_the_wire_passes_with_the_pillar_on_its_side():
    robot_south = (0.0, -10.0)
    assert SECTION.corners[SECTION.supporting_corner(robot_south, 1, outgoing=False)].tolist() == [
        HX,
        -HY,
    ]
    assert SECTION.corners[SECTION.supporting_corner(robot_south, -1, outgoing=False)].tolist() == [
        -HX,
        -HY,
    ]


def test_winding_is_the_wires_total_turn_around_the_corners():
    """A wire from far south whose end goes round far away, counter-clockwise: by hand,
    the wire's heading turns from the incoming atan2(10 - hy, hx) to the last segment's."""
    robot = np.array([0.0, -10.0])
    incoming = math.degrees(math.atan2(10.0 - HY, HX))
    angles = np.radians(np.arange(-90.0, 360.0 + 90.0 + 0.1, 1.0))
    far = 10.0 * np.column_stack([np.cos(angles), np.sin(angles)])
    theta = np.degrees(winding_along(SECTION, robot, far, 1))
    by_hand = {  # polar angle of the end -> heading of the last segment
        0.0: math.degrees(math.atan2(HY, 10.0 - HX)),  # east: no contact yet (0)
        90.0: math.degrees(math.atan2(10.0 - HY, -HX)),  # north: over SE and NE
        180.0: 180 + math.degrees(math.atan2(HY, 10.0 - HX)),  # west: over NW
        270.0: 270 + math.degrees(math.atan2(HX, 10.0 - HY)),  # south again
        360.0: 360 + math.degrees(math.atan2(HY, 10.0 - HX)),
        450.0: 360 + math.degrees(math.atan2(10.0 - HY, -HX)),  # one full turn and a bit
    }
    for polar, heading in by_hand.items():
        k = int(round(polar + 90.0))
        assert theta[k] == pytest.approx(max(0.0, heading - incoming), abs=0.05)
    assert np.all(np.diff(theta) >= -1e-9)  # winding only grows going round


@pytest.mark.parametrize("direction", [1, -1])
def test_plan_reaches_the_target_winding_and_keeps_it_on_departure(direction):
    robot_xy = np.array([-0.2, -1.5])
    start = np.array([0.3, -1.6, 0.8])
    target = 2 * math.pi + math.radians(40.0)
    plan = plan_wrap(SECTION, 0.45, 1.9, start, robot_xy, direction, target, departure=0.3)
    path = plan.path
    np.testing.assert_allclose(path.sample(0.0)[0], start)
    assert plan.predicted_winding >= target
    assert plan.predicted_winding < target + math.radians(3.0)
    sigmas = np.linspace(0.0, path.length, 3000)
    points = np.array([path.sample(s)[0] for s in sigmas])
    sweep = (sigmas >= path.lengths[0]) & (sigmas <= path.lengths[:2].sum())
    distances = np.array([SECTION.distance(p[:2]) for p in points[sweep]])
    np.testing.assert_allclose(distances, 0.45, atol=1e-6)
    np.testing.assert_allclose(points[sweep][:, 2], 1.9)
    theta = winding_along(SECTION, robot_xy, points[:, :2], direction)
    departure = sigmas >= path.lengths[:2].sum()
    np.testing.assert_allclose(theta[departure], plan.predicted_winding, atol=2e-3)
    # the unwrap flies it back: the wire ends with no winding left
    unwrap = plan_unwrap(plan, points[-1])
    back = np.array(
        [unwrap.path.sample(s)[0][:2] for s in np.linspace(0, unwrap.path.length, 3000)]
    )
    theta_back = winding_along(SECTION, robot_xy, np.vstack([points[:, :2], back]), direction)
    assert theta_back[-1] == 0.0
    assert min(SECTION.distance(p) for p in back) > 0.45 - 1e-6


def test_bad_plans_are_refused():
    with pytest.raises(ConfigError, match=r"direction must be \+1 \(ccw\) or -1 \(cw\)"):
        plan_wrap(SECTION, 0.45, 1.9, [0, -1, 1], [0, -2], direction=2)
    with pytest.raises(ConfigError, match="clearance must be positive"):
        OffsetCurve(SECTION, 0.0)
    with pytest.raises(ConfigError, match="target winding must be positive"):
        plan_wrap(SECTION, 0.45, 1.9, [0, -1, 1], [0, -2], winding=-1.0)
