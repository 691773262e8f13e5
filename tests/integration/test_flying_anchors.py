"""Paper Sec. IV-C in simulation: two flying anchors wrap two wires round two ceiling
pillars, CubiX tensions up and moves up/down and left/right by tension commands, then the
wires are released and unwound and the drones land. And the failure handling: a tag hidden
for the whole approach, and a wrap with too few turns.

Stated bounds (checked against ``/sim/truth``, which the executor never reads):

- every wrap winds at least 360 deg (one full turn; the anchor needs 375 deg);
- the drone never comes closer to the pillar than its clearance (0.4 m) minus 0.10 m;
- the tag-based estimate is within 3 cm of the truth 95 % of the time and 6 cm always;
- each hold ends within 3 cm of the static equilibrium of its tension targets.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from scipy.optimize import least_squares

from cubix_mission.log import LogReader
from cubix_mission.mission.schema import load_mission
from cubix_mission.robot import load_robot
from cubix_mission.spatial import exp_so3, matrix_from_quat_xyzw, matrix_from_rpy
from tests.integration.conftest import MISSIONS, run_mission

pytestmark = pytest.mark.slow
CLEARANCE, CLEARANCE_TOLERANCE = 0.4, 0.10
ESTIMATE_P95, ESTIMATE_MAX = 0.03, 0.06


def windows(reader):
    out = {}
    for t, m in reader.read_topic("/mission/step"):
        a, b = out.get(m["name"], (None, None))
        if m["status"] == "started" and a is None:
            a = t
        if m["status"] in ("succeeded", "failed"):
            b = t
        out[m["name"]] = (a, b)
    return out


def truth_series(reader):
    truth = reader.read_topic("/sim/truth")
    return np.array([t for t, _ in truth]), [m for _, m in truth]


def static_equilibrium(robot, anchors, winches, tensions, y, z, yaw0):
    """Independent statics: the pose at which wires of the given tensions hold the body
    (forces and moments about its centre balance: six equations in the position and the
    rotation), solved from a guess at ``(0, y, z)``; returns the position [m]."""
    g = np.array([0.0, 0.0, -robot.mass * 9.80665])
    R0 = matrix_from_rpy([0.0, 0.0, yaw0])

    def residual(x):
        p, R = x[:3], exp_so3(x[3:]) @ R0
        force, moment = g.copy(), np.cross(R @ robot.com_in_body, g)
        for a, w, f in zip(anchors, winches, tensions, strict=True):
            e = R @ robot.exit_points_in_body[w] + p
            u = (a - e) / np.linalg.norm(a - e)
            force += f * u
            moment += np.cross(e - p, f * u)
        return np.concatenate([force, moment])

    return least_squares(residual, [0.0, y, z, 0.0, 0.0, 0.0]).x[:3]


#: the tests that read the shared run's truth run on the protocol-link tests' worker,
#: which reads it too: its /sim/truth is decoded once (2.6 CPU-s a decode)
SHARED_TRUTH = pytest.mark.xdist_group("links")


@SHARED_TRUTH
def test_flying_anchors_mission(mission_log):
    code, reader = mission_log("flying_anchors")
    assert code == 0
    mission = load_mission(MISSIONS / "flying_anchors.yaml")
    win = windows(reader)
    t, truth = truth_series(reader)

    def at(time):
        return truth[min(np.searchsorted(t, time), len(t) - 1)]

    # each wrap winds at least a full turn, and the anchors caught: from tension-up to the
    # release the wires are tied at the corners the mission computed from the pillars
    tension_up = win["tension_up"]
    for wire in mission.wires:
        wraps = [next(w for w in m["wraps"] if w["winch"] == wire.winch) for m in truth]
        assert max(w["winding"] for w in wraps) >= 2 * math.pi
        during = [
            w
            for time, w in zip(t, wraps, strict=True)
            if tension_up[1] <= time <= win["slacken"][1]
        ]
        assert all(w["state"] == "anchored" for w in during)
        # the corner exactly; the height of the loop is the drone's when it caught
        np.testing.assert_allclose(during[0]["anchor"][:2], wire.anchor_position[:2], atol=1e-9)
        assert abs(during[0]["anchor"][2] - wire.anchor_position[2]) < 0.02
    # the anchors held: tension-up reeled in (almost) nothing
    step = [m for _, m in reader.read_topic("/mission/step") if m["name"] == "tension_up"]
    assert step[-1]["status"] == "succeeded"
    reeled = [
        float(x) for x in step[-1]["message"].split("reeled in ")[1].split(" m")[0].split(",")
    ]
    assert max(reeled) < 0.05
    # closest approach to the pillars
    clearance = [w["drone_clearance"] for m in truth for w in m["wraps"] if "drone_clearance" in w]
    print(f"closest approach {min(clearance):.3f} m (clearance {CLEARANCE} m)")
    assert min(clearance) >= CLEARANCE - CLEARANCE_TOLERANCE
    # the tag-based estimate against the truth
    pillars = {p.name: p for p in mission.environment.pillars}
    # (up to the landing, which descends below the tags and dead-reckons 1.7 m on the
    # drone's odometry: measured up to 6.6 cm there, bounded at 6 % of the descent)
    landing = win["land_both"][0]
    for drone in mission.drones:
        errors, blind = [], []
        for time, m in reader.read_topic(f"/drone/{drone.name}/tag"):
            e = m["estimate"]
            if not e["ok"]:
                continue
            origin = pillars[e["frame"][len("pillar/") :]].position
            estimate = np.asarray(e["position"]) + [origin[0], origin[1], 0.0]
            true = next(d for d in at(time)["drones"] if d["name"] == drone.name)["position"]
            (errors if time < landing else blind).append(float(np.linalg.norm(estimate - true)))
        errors = np.array(errors)
        print(
            f"{drone.name}: estimate error median {np.median(errors) * 100:.1f} cm, "
            f"p95 {np.percentile(errors, 95) * 100:.1f} cm, max {errors.max() * 100:.1f} cm; "
            f"landing max {max(blind) * 100:.1f} cm"
        )
        assert len(errors) > 1000 and len(blind) >= 5
        assert np.percentile(errors, 95) < ESTIMATE_P95 and errors.max() < ESTIMATE_MAX
        assert max(blind) < 0.06 * 1.7
    # CubiX moves up/down and left/right by the amounts the tension targets ask
    robot = load_robot("cubix")
    anchors = [w.anchor_position for w in mission.wires]
    winches = [w.winch for w in mission.wires]
    ended = {}
    for s in mission.steps:
        if s.kind != "tension" or s.name in ("set_down", "slacken"):
            continue
        targets = [s.params["targets"][w.name] for w in mission.wires]
        position = np.asarray(at(win[s.name][1])["position"])
        guess_y = 0.25 * np.sign(targets[0] - targets[1])
        expected = static_equilibrium(
            robot, anchors, winches, targets, guess_y, 0.55, mission.start.rpy[2]
        )
        print(f"{s.name}: at {np.round(position, 3)}, statics {np.round(expected, 3)}")
        np.testing.assert_allclose(position, expected, atol=0.03)
        ended[s.name] = position
    assert ended["up"][2] - ended["centre"][2] > 0.2
    assert ended["centre"][2] - ended["down"][2] > 0.1
    assert ended["right"][1] - ended["left"][1] > 0.4
    # released and unwound, drones on the ground
    end = truth[-1]
    assert all(w["state"] == "carried" and w["winding"] == 0.0 for w in end["wraps"])
    assert not any(end["attached"])
    assert all(not d["flying"] for d in end["drones"])


@SHARED_TRUTH
def test_per_drone_metrics_of_the_run_summary(mission_log, mission_finished):
    """``run --json``'s per-drone metrics agree with the log: the tag detections with
    the /drone/<name>/tag messages, the wraps with the truth's winding when each deploy
    ended, the closest approach with the truth's drone-to-pillar clearance."""
    _, reader = mission_log("flying_anchors")
    drones = mission_finished("flying_anchors")["drones"]
    mission = load_mission(MISSIONS / "flying_anchors.yaml")
    assert sorted(drones) == sorted(d.name for d in mission.drones)
    t, truth = truth_series(reader)
    steps = [m for _, m in reader.read_topic("/mission/step")]
    ended = {m["name"]: m["t"] for m in steps if m["status"] == "succeeded"}
    for spec in mission.drones:
        m = drones[spec.name]
        tags = [msg for _, msg in reader.read_topic(f"/drone/{spec.name}/tag")]
        assert m["frames"] == len(tags) > 100
        assert m["tag_detections"] == sum(len(msg["detections"]) for msg in tags)
        assert m["frames_with_tags"] == sum(bool(msg["detections"]) for msg in tags)
        assert len(m["wraps"]) == 1
        wrap = m["wraps"][0]
        winch = mission.wire(wrap["wire"]).winch
        flat = [c for s in mission.steps for c in (s, *s.children)]
        name = next(
            c.name for c in flat if c.kind == "deploy_anchor" and c.params["drone"] == spec.name
        )
        at_end = truth[min(np.searchsorted(t, ended[name]), len(t) - 1)]
        true_winding = next(w["winding"] for w in at_end["wraps"] if w["winch"] == winch)
        assert wrap["winding_deg"] >= wrap["target_deg"] > 360.0
        assert abs(wrap["winding_deg"] - math.degrees(true_winding)) < 15.0
        mine = [w for msg in truth for w in msg["wraps"] if w["drone"] == spec.name]
        clearance = [w["drone_clearance"] for w in mine if w.get("drone_clearance") is not None]
        assert m["pillar"] == wrap["pillar"]
        assert abs(m["closest_approach_m"] - min(clearance)) < ESTIMATE_MAX


@SHARED_TRUTH
def test_each_drone_camera_frame_is_on_tf(mission_log):
    """The images' frame ``<drone>/camera`` is on /tf: at the drone, looking (optical z)
    along its true heading, image y down."""
    _, reader = mission_log("flying_anchors")
    t, truth = truth_series(reader)
    checked = 0
    for time, msg in reader.read_topic("/tf")[::10]:
        true = truth[min(np.searchsorted(t, time), len(t) - 1)]
        frames = {f["child_frame_id"]: f for f in msg["transforms"]}
        for d in true.get("drones", []):
            f = frames[f"{d['name']}/camera"]
            q = f["rotation"]
            R = matrix_from_quat_xyzw([q["x"], q["y"], q["z"], q["w"]])
            p = [f["translation"][k] for k in "xyz"]
            assert np.linalg.norm(np.subtract(p, d["position"])) < 0.1
            heading = [math.cos(d["yaw"]), math.sin(d["yaw"]), 0.0]
            assert R[:, 2] @ heading > 0.99 and R[2, 1] < -0.99  # forward, y down
            checked += 1
    assert checked > 50


def one_drone_mission(tmp_path, name: str, deploy: dict, faults=None) -> tuple[int, LogReader]:
    """The shipped mission reduced to drone d_a and wire w_a, with these deploy settings."""
    doc = yaml.safe_load((MISSIONS / "flying_anchors.yaml").read_text())
    doc["name"] = name
    doc["environment"]["pillars"] = doc["environment"]["pillars"][:1]
    doc["wires"] = doc["wires"][:1]
    doc["drones"] = doc["drones"][:1]
    step = {"name": "deploy_a", "drone": "d_a", "wire": "w_a", "height": 1.7, **deploy}
    doc["steps"] = [
        {"deploy_anchor": step},
        {
            "tension_up": {
                "name": "tension_up",
                "wires": "all",
                "tension": 8.0,
                "max_reel_in": 0.5,
                "timeout": 40,
            }
        },
    ]
    if faults:
        doc["faults"] = faults
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    log = tmp_path / f"{name}.mcap"
    return run_mission(path, log), LogReader(log)


def test_tags_hidden_for_the_whole_approach_fail_the_deploy_after_its_retry(tmp_path):
    code, reader = one_drone_mission(
        tmp_path,
        "blind_approach",
        {"on_failure": "retry", "retries": 1},
        faults=[{"kind": "tag_occlusion", "time": 0.0, "drone": "d_a"}],
    )
    assert code == 1
    events = [
        (m["status"], m["attempt"], m["message"])
        for _, m in reader.read_topic("/mission/step")
        if m["name"] == "deploy_a"
    ]
    failed = [e for e in events if e[0] == "failed"]
    assert [e[1] for e in failed] == [1, 2]  # the first attempt and its retry
    assert ("retrying", 1) in [(e[0], e[1]) for e in events]
    for _, _, message in failed:
        assert "no AprilTag of pillar_a seen during the approach" in message
    faults = [m["kind"] for _, m in reader.read_topic("/mission/fault")]
    assert "safe_stop" in faults


def test_too_few_turns_slip_and_tension_up_reports_it(tmp_path):
    code, reader = one_drone_mission(tmp_path, "short_wrap", {"turns": 0.75})
    assert code == 1
    steps = {
        m["name"]: m
        for _, m in reader.read_topic("/mission/step")
        if m["status"] in ("succeeded", "failed")
    }
    assert steps["deploy_a"]["status"] == "succeeded"  # the drone flew its (short) path
    assert steps["tension_up"]["status"] == "failed"
    assert "its anchor did not hold" in steps["tension_up"]["message"]
    _, truth = truth_series(reader)
    wraps = [m["wraps"][0] for m in truth]
    assert max(w["winding"] for w in wraps) < 2 * math.pi  # 0.75 turn + 40 deg: no crossing
    assert all(w["state"] == "carried" for w in wraps)  # never caught
