"""Flying anchors over real protocols: in one run, drone d_a deploys its wire round
pillar_a over a Tello SDK link and d_b round pillar_b over a MAVLink link (the shipped
mission's parallel deploy), each to a simulated endpoint on an ephemeral 127.0.0.1
port, with the world stepping the drones (issue 6, item 6).

The mission is ``flying_anchors`` with its first two steps (``deploy_both``,
``tension_up``): the full mission over the links would add minutes to the suite, and
one paced run for both protocols takes half the wall time of a run for each. The
reference is the shipped mission flown over the in-process links (the session's
``mission_log("flying_anchors")``, same seed, same drone streams). Stated tolerances
against it, per drone:

- winding at the catch within 10 deg (in-process 400-402 deg; over the links 400-402);
- the anchor held at the same corner (x, y exactly) and loop height within 3 cm;
- CubiX at the end of tension-up within 1 cm;
- plus the in-process run's own bounds: clearance, estimate error p95 (3 cm) and max
  (6 cm; over Tello 10 cm: the Tello reports its velocity in whole dm/s and its yaw in
  whole degrees at 10 Hz, and has no position, so its odometry between tag fixes is
  coarser; measured at f2d33ee: 5.0 cm max, p95 2.3 cm; 6.8 cm max earlier).

And a link lost mid-deploy (``drone_link_loss`` stops the endpoint) fails the deploy
step with the link's message, recorded in the log (d_a alone over MAVLink).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from cubix_mission.log import LogReader
from tests.integration.conftest import MISSIONS, run_mission
from tests.integration.test_flying_anchors import (
    CLEARANCE,
    CLEARANCE_TOLERANCE,
    ESTIMATE_MAX,
    ESTIMATE_P95,
    truth_series,
    windows,
)

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("links")]
WINDING_TOLERANCE = math.radians(10.0)
ANCHOR_HEIGHT_TOLERANCE = 0.03
BODY_TOLERANCE = 0.01
TELLO_ESTIMATE_MAX = 0.10
#: the Tello SDK's state stream (integer units, UDP on wall time) makes the tag estimate
#: fused with it coarser than in-process (measured 3.0-4.7 cm p95 at the 320 x 240,
#: 15 Hz guidance camera; 3.0 cm with the old 480 x 360 one)
TELLO_ESTIMATE_P95 = 0.05


LINKS = {
    "mavlink": {"type": "mavlink", "url": "udpin:0.0.0.0:14540"},
    "tello": {"type": "tello", "host": "192.168.10.1", "port": 8889, "state_port": 8890},
}
#: the run over both protocols: drone -> (link kind, its winch, its pillar's position)
BOTH = {"d_a": ("tello", 0, (0.0, 1.4)), "d_b": ("mavlink", 2, (0.0, -1.4))}


def reduced_mission(tmp_path, kind: str, steps: int = 2, faults=None) -> tuple[int, LogReader]:
    """The shipped mission for d_a alone over link ``kind``, its first ``steps`` steps."""
    doc = yaml.safe_load((MISSIONS / "flying_anchors.yaml").read_text())
    doc["name"] = f"flying_anchor_{kind}"
    doc["environment"]["pillars"] = doc["environment"]["pillars"][:1]
    doc["wires"] = doc["wires"][:1]
    doc["drones"] = doc["drones"][:1]
    # the mission's address is replaced by the endpoint's loopback port
    doc["drones"][0]["link"] = dict(LINKS[kind])
    deploy = doc["steps"][0]["parallel"]["steps"][0]
    doc["steps"] = [deploy, doc["steps"][1]][:steps]
    if faults:
        doc["faults"] = faults
    path = tmp_path / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    log = tmp_path / f"{kind}.mcap"
    return run_mission(path, log), LogReader(log)


@pytest.fixture(scope="module")
def both_links(tmp_path_factory) -> tuple[int, LogReader]:
    """The shipped mission's parallel deploy and tension-up with each drone on the link
    :data:`BOTH` gives it (the mission's addresses are replaced by the endpoints'
    loopback ports)."""
    doc = yaml.safe_load((MISSIONS / "flying_anchors.yaml").read_text())
    doc["name"] = "flying_anchors_over_links"
    for drone in doc["drones"]:
        drone["link"] = dict(LINKS[BOTH[drone["name"]][0]])
    doc["steps"] = doc["steps"][:2]
    tmp = tmp_path_factory.mktemp("links")
    path, log = tmp / "links.yaml", tmp / "links.mcap"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return run_mission(path, log), LogReader(log)


def anchoring(reader, winch: int = 0, drone: str = "d_a", pillar=(0.0, 1.4)) -> dict:
    """Winding at the catch, the anchor, CubiX at the end of tension-up, closest approach
    and the estimate errors of ``drone``, from the log's truth."""
    t, truth = truth_series(reader)
    end = windows(reader)["tension_up"][1]
    wraps = [next(w for w in m["wraps"] if w["winch"] == winch) for m in truth]
    caught = next(i for i, w in enumerate(wraps) if w["state"] == "anchored")
    at_end = truth[min(np.searchsorted(t, end), len(t) - 1)]
    clearance = [w["drone_clearance"] for w in wraps if "drone_clearance" in w]
    errors = []
    for time, m in reader.read_topic(f"/drone/{drone}/tag"):
        e = m["estimate"]
        if e["ok"] and e["frame"] == f"pillar/pillar_{drone[-1]}":
            i = min(np.searchsorted(t, time), len(t) - 1)
            true = next(d for d in truth[i]["drones"] if d["name"] == drone)["position"]
            estimate = np.asarray(e["position"]) + [pillar[0], pillar[1], 0.0]
            if time <= end:
                errors.append(float(np.linalg.norm(estimate - true)))
    return {
        "winding": wraps[caught - 1]["winding"],
        "anchor": np.asarray(wraps[caught]["anchor"]),
        "body": np.asarray(at_end["position"]),
        "clearance": min(clearance),
        "errors": np.array(errors),
    }


@pytest.mark.parametrize("drone", sorted(BOTH))
def test_anchor_deployed_over_protocol_link_matches_in_process_link(both_links, drone, mission_log):
    kind, winch, pillar = BOTH[drone]
    code, reader = both_links
    assert code == 0
    steps = {m["name"]: m for _, m in reader.read_topic("/mission/step")}
    assert steps[f"deploy_{drone[-1]}"]["status"] == steps["tension_up"]["status"] == "succeeded"
    assert not [m for _, m in reader.read_topic("/mission/fault")]
    states = [m for _, m in reader.read_topic(f"/drone/{drone}/state")]
    assert len(states) > 500 and all(s["link_ok"] for s in states)
    got = anchoring(reader, winch, drone, pillar)
    ref_code, ref_reader = mission_log("flying_anchors")
    assert ref_code == 0
    ref = anchoring(ref_reader, winch, drone, pillar)
    print(
        f"{drone} over {kind}: winding {math.degrees(got['winding']):.1f} deg (in-process "
        f"{math.degrees(ref['winding']):.1f}), anchor {np.round(got['anchor'], 3)} "
        f"({np.round(ref['anchor'], 3)}), body {np.round(got['body'], 4)} "
        f"({np.round(ref['body'], 4)}), clearance {got['clearance']:.3f} m, estimate p95 "
        f"{np.percentile(got['errors'], 95) * 100:.1f} cm, max {got['errors'].max() * 100:.1f} cm"
    )
    assert got["winding"] >= 2 * math.pi + math.radians(15.0)  # enough to catch
    assert abs(got["winding"] - ref["winding"]) < WINDING_TOLERANCE
    np.testing.assert_allclose(got["anchor"][:2], ref["anchor"][:2], atol=1e-9)
    assert abs(got["anchor"][2] - ref["anchor"][2]) < ANCHOR_HEIGHT_TOLERANCE
    np.testing.assert_allclose(got["body"], ref["body"], atol=BODY_TOLERANCE)
    assert got["clearance"] >= CLEARANCE - CLEARANCE_TOLERANCE
    assert len(got["errors"]) > 500
    assert np.percentile(got["errors"], 95) < (
        TELLO_ESTIMATE_P95 if kind == "tello" else ESTIMATE_P95
    )
    assert got["errors"].max() < (TELLO_ESTIMATE_MAX if kind == "tello" else ESTIMATE_MAX)


def test_link_lost_mid_deploy_fails_the_step_and_the_log_records_it(tmp_path):
    fault = {"kind": "drone_link_loss", "time": 12.0, "drone": "d_a"}
    code, reader = reduced_mission(tmp_path, "mavlink", steps=1, faults=[fault])
    assert code == 1
    events = [(t, m) for t, m in reader.read_topic("/mission/step") if m["name"] == "deploy_a"]
    failed = [(t, m) for t, m in events if m["status"] == "failed"]
    assert len(failed) == 2, events  # the attempt and its retry (on_failure: retry, retries: 1)
    t_failed, message = failed[0][0], failed[0][1]["message"]
    assert "drone d_a: link lost" in message
    assert "heartbeat" in message or "LOCAL_POSITION_NED" in message
    # telemetry silent for 1 s (wall) makes the state stale, then the step's 2 s pass
    assert 12.0 + 2.0 < t_failed < 12.0 + 12.0
    states = reader.read_topic("/drone/d_a/state")
    assert all(m["link_ok"] for t, m in states if t < 12.0)
    assert not any(m["link_ok"] for t, m in states if t > t_failed - 2.0)
    faults = [m for _, m in reader.read_topic("/mission/fault")]
    assert [f["kind"] for f in faults] == ["safe_stop"]
    assert "step deploy_a failed: drone d_a: link lost" in faults[0]["message"]
