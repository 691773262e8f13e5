"""Payload identification (issue 16, item 5): the estimator against the gravity wrench
of a known body and payload, and the step on the simulated frame with a box heavier
than the mission says."""

from __future__ import annotations

import numpy as np
import pytest

from cubix_mission.payload_id import MIN_MASS, estimate_payload
from cubix_mission.spatial import matrix_from_rpy

G = 9.80665
BODY_MASS, BODY_COM = 4.5, np.array([0.0, 0.0, -0.01])


def gravity_wrench(R, mass, com_in_body):
    """The wrench [N, N m] that holds ``mass`` with its CoM at ``R com`` still."""
    weight = np.array([0.0, 0.0, mass * G])
    return np.r_[weight, np.cross(R @ com_in_body, weight)]


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.08, -0.05, 0.6)])
def test_mass_and_horizontal_com_from_the_held_wrench(rpy):
    """Body and a 1.3 kg box whose CoM is 2 cm off the nominal hook point: the estimate
    gives the mass and the CoM's horizontal (world) components back; the vertical one is
    not observable at one attitude and keeps the nominal's."""
    R = matrix_from_rpy(rpy)
    nominal = np.array([0.0, 0.0, -0.23])
    true = np.array([0.02, -0.015, -0.23])
    w = gravity_wrench(R, BODY_MASS, BODY_COM) + gravity_wrench(R, 1.3, true)
    est = estimate_payload(w, R, BODY_MASS, BODY_COM, G, nominal)
    assert est.mass == pytest.approx(1.3, rel=1e-12)
    assert est.com_estimated and est.horizontal_force == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose((R @ est.com_in_body)[:2], (R @ true)[:2], atol=1e-12)
    assert (R @ est.com_in_body)[2] == pytest.approx((R @ nominal)[2], abs=1e-12)
    if rpy == (0.0, 0.0, 0.0):
        np.testing.assert_allclose(est.com_in_body, true, atol=1e-12)
    # the body's own error is taken up: 90 g more body reads as 90 g more payload
    heavier = gravity_wrench(R, BODY_MASS + 0.09, BODY_COM) + gravity_wrench(R, 1.3, true)
    assert estimate_payload(heavier, R, BODY_MASS, BODY_COM, G, nominal).mass == pytest.approx(
        1.39, rel=1e-12
    )


def test_no_payload_keeps_the_nominal_com_and_bad_input_is_refused():
    R = np.eye(3)
    nominal = np.array([0.0, 0.0, -0.23])
    w = gravity_wrench(R, BODY_MASS + 0.5 * MIN_MASS, BODY_COM)
    est = estimate_payload(w, R, BODY_MASS, BODY_COM, G, nominal)
    assert est.mass == pytest.approx(0.5 * MIN_MASS) and not est.com_estimated
    np.testing.assert_array_equal(est.com_in_body, nominal)
    with pytest.raises(ValueError, match="finite 6-vector"):
        estimate_payload(np.r_[w[:5], np.nan], R, BODY_MASS, BODY_COM, G, nominal)


def test_the_step_weighs_a_box_heavier_than_the_mission_says(tmp_path):
    """frame_8wire to its hook, 5.5 cm up, then ``identify_payload`` on a 6 cm rise: the
    plant's box weighs 1.3 kg (``payload_mass_scale: 1.3``), the mission says 1.0. The
    step reports the plant's mass within 2 % and the controller's gravity compensation
    holds that mass from then on (the body's 4.5 kg plus the estimate)."""
    import re
    from pathlib import Path

    from cubix_mission.cli import main
    from cubix_mission.log_reader import LogReader

    source = Path(__file__).resolve().parents[2] / "missions" / "frame_8wire.yaml"
    head = source.read_text().split("  - move:\n      name: lift_box")[0]
    steps = (
        "  - move: {name: clear, to: {position: [0.0, -0.22, 0.36]}, duration: 1.5}\n"
        "  - identify_payload: {name: weigh, rise: 0.06, duration: 2.0}\n"
        "  - hold: {name: hold, duration: 1.0}\n"
    )
    mission = tmp_path / "weigh.yaml"
    mission.write_text(head + steps)
    reality = tmp_path / "heavy.yaml"
    reality.write_text("preset: ideal\npayload_mass_scale: 1.3\n")
    log = tmp_path / "weigh.mcap"
    args = ["run", str(mission), "--reality", str(reality), "--log", str(log), "--quiet"]
    assert main(args) == 0
    reader = LogReader(log)
    (done,) = [
        m for _, m in reader.read_topic("/mission/step")
        if m["name"] == "weigh" and m["status"] == "succeeded"
    ]  # fmt: skip
    mass = float(re.search(r"box: ([0-9.]+) kg", done["message"]).group(1))
    assert mass == pytest.approx(1.3, rel=0.02), done["message"]
    # from then on the controller's gravity compensation holds the identified box
    steps = {
        m["name"]: t for t, m in reader.read_topic("/mission/step") if m["status"] == "started"
    }
    gravity = [m["gravity"][2] for t, m in reader.read_topic("/cubix/wrench") if t > steps["hold"]]
    assert np.allclose(gravity, (4.5 + mass) * 9.80665, atol=0.01), gravity[:3]
