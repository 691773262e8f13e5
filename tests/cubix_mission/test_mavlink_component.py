"""CubiX as a MAVLink component (``run --mavlink``): real clients on loopback.

A short mission runs on the MockBackend in a thread; its backend script holds the
run at a gate a moment into the move, so the ground station sees it mid-way and its
commands are taken at known points. Clients: a bare pymavlink ground station
(``tests/drone/mavlink_gcs.py``'s ``Gcs``, written from the MAVLink spec) and MAVSDK.
"""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import pytest

from cubix_mission.mavlink_component import _COMMANDS, PHASES, MavlinkComponent
from cubix_mission.mission.executor import RunOutcome
from cubix_mission.operator import Observers
from drone.mavlink_protocol import mavlink2
from drone.mavlink_signing import SigningKey, install_signing
from drone.mavlink_signing_state import SigningState
from tests.cubix_mission.mission.helpers import FRAME, FRAME_START, run
from tests.drone.mavlink_gcs import Gcs, mavsdk_system

pytestmark = pytest.mark.slow  # on wall time (sockets, a real-time run): scheduled first

m = mavlink2
MOVE = """  - attach_anchor: {name: tie, wires: all}
  - move: {name: up, to: {position: [0.0, 0.0, 0.2]}, duration: 0.5, settle: 0.1}
"""
SYSID = 7


class GatedRun:
    """The mission in a thread with the component attached; the run waits at ``t_gate``
    until :meth:`open` (10 s at most); while paused each tick sleeps 2 ms (bounded CPU)."""

    def __init__(self, tmp_path, component: MavlinkComponent, t_gate: float = 0.2) -> None:
        self.component, self.gate, self.at_gate = component, threading.Event(), threading.Event()
        self.result = None

        def setup(backend, ex):
            ex.observer = Observers(ex.observer, component)
            component.attach(ex).start()
            backend.follow(lambda: ex.ctx.reference)

            def script(b, t):
                if t >= t_gate and not self.gate.is_set():
                    self.at_gate.set()
                    self.gate.wait(10.0)
                if ex.commands.paused:
                    time.sleep(0.002)

            backend.script(script)
            self.executor, self.backend = ex, backend

        def target():
            self.result, *_ = run(tmp_path, MOVE, head=FRAME, setup=setup, position=FRAME_START)

        self.thread = threading.Thread(target=target, daemon=True)
        self.thread.start()
        assert self.at_gate.wait(10.0), "the run did not reach its gate"

    def open(self) -> None:
        self.gate.set()

    def open_on_command(self) -> None:
        """Open the gate once the component has queued a command (from another thread:
        a client's call that waits for its COMMAND_ACK)."""

        def wait():
            deadline = time.monotonic() + 5.0
            while not self.component._pending and time.monotonic() < deadline:
                time.sleep(0.005)
            self.gate.set()

        threading.Thread(target=wait, daemon=True).start()

    def close(self) -> None:
        """After a failed test: end the run (aborted), whatever state it is in."""
        if self.thread.is_alive():
            self.executor.commands.queue.submit("abort", "test")
            self.finish()

    def finish(self, timeout: float = 10.0):
        self.gate.set()
        self.thread.join(timeout)
        assert not self.thread.is_alive()
        return self.result


def command(gcs: Gcs, cmd: int, *params: float):
    p = (list(params) + [0.0] * 7)[:7]
    gcs.mav.command_long_send(SYSID, 1, cmd, 0, *p)
    return gcs.recv("COMMAND_ACK", 3.0, command=cmd)


def test_a_ground_station_sees_the_run_and_pauses_and_resumes_it(tmp_path):
    component = MavlinkComponent("udpin:127.0.0.1:0", system_id=SYSID)
    gated = GatedRun(tmp_path, component)
    gcs = Gcs(component.port)
    try:
        hb = gcs.recv("HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (SYSID, 1)
        assert (hb.type, hb.autopilot) == (m.MAV_TYPE_GENERIC, m.MAV_AUTOPILOT_GENERIC)
        assert hb.custom_mode == PHASES["running"] and hb.system_status == m.MAV_STATE_ACTIVE
        pos = gcs.recv("LOCAL_POSITION_NED")
        z = gated.executor.ctx.state.position_in_world[2]  # the last tick's, what is sent
        assert 0.14 < z < 0.19 and pos.z == pytest.approx(-z, abs=1e-6)  # NED: z down
        assert (pos.x, pos.y) == pytest.approx((0.0, 0.0), abs=1e-6) and pos.vz < -0.05
        att = gcs.recv("ATTITUDE")
        assert max(abs(att.roll), abs(att.pitch), abs(att.yaw)) < 1e-6
        current = gcs.recv("MISSION_CURRENT")
        assert (current.seq, current.total, current.mission_state) == (1, 2, 3)
        tensions = {}
        while len(tensions) < 8:
            msg = gcs.recv("NAMED_VALUE_FLOAT")
            tensions[msg.name] = msg.value
        assert set(tensions) == {f"T_w{i}" for i in range(8)}
        assert all(0.0 < f <= 180.0 for f in tensions.values())
        assert gcs.recv("SYS_STATUS").errors_count1 == 0
        gcs.mav.mission_request_list_send(SYSID, 1, 0)
        assert gcs.recv("MISSION_COUNT").count == 0  # the steps are no MAVLink mission
        gcs.mav.param_request_list_send(SYSID, 1)
        param = gcs.recv("PARAM_VALUE")
        assert (param.param_id, param.param_value, param.param_count) == ("SYSID_THISMAV", 7, 1)
        gcs.mav.param_set_send(SYSID, 1, b"SYSID_THISMAV", 9.0, m.MAV_PARAM_TYPE_REAL32)
        assert gcs.recv("PARAM_VALUE").param_value == 7  # read-only: sent back unchanged
        gated.open_on_command()  # the run goes on once the pause is queued
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == m.MAV_RESULT_ACCEPTED
        hb = gcs.recv("HEARTBEAT", 3.0, custom_mode=PHASES["paused"])
        held = gated.backend.position_in_world.copy()
        assert gcs.recv("MISSION_CURRENT", 3.0, mission_state=4).seq == 1
        # refusals: bad parameter, already paused, not ours, unsupported
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, math.nan).result == m.MAV_RESULT_DENIED
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == m.MAV_RESULT_DENIED
        assert command(gcs, m.MAV_CMD_DO_FLIGHTTERMINATION, 0).result == m.MAV_RESULT_DENIED
        assert command(gcs, m.MAV_CMD_NAV_TAKEOFF, 0).result == m.MAV_RESULT_UNSUPPORTED
        assert command(gcs, m.MAV_CMD_REQUEST_MESSAGE, 148).result == m.MAV_RESULT_ACCEPTED
        version = [x for x in gcs.seen if x.get_type() == "AUTOPILOT_VERSION"]  # before the ack
        assert version and version[0].capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        gcs.mav.command_long_send(SYSID + 1, 1, m.MAV_CMD_DO_PAUSE_CONTINUE, 0, 1, 0, 0, 0, 0, 0, 0)
        assert not gcs.quiet("COMMAND_ACK", 0.3)  # another system's command: not answered
        np.testing.assert_array_equal(gated.backend.position_in_world, held)  # still paused
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 1).result == m.MAV_RESULT_ACCEPTED
        result = gated.finish()
        assert result.outcome is RunOutcome.SUCCEEDED, result.message
        np.testing.assert_allclose(gated.backend.position_in_world, [0.0, 0.0, 0.2], atol=1e-9)
        component.finish(result.outcome.value)
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == m.MAV_RESULT_DENIED
        gcs.quiet("STATUSTEXT", 0.3)
        texts = " | ".join(gcs.texts())  # ("up started" went out before the station came)
        for said in ("up paused: from mavlink", "pause: already paused",
                     "up resumed: from mavlink after", "up succeeded", "mission succeeded",
                     "pause: the run has ended"):  # fmt: skip
            assert said in texts, said
        logged = [(c["command"], c["source"], c["accepted"]) for c in _commands(gated)]
        assert logged == [("pause", "mavlink", True), ("pause", "mavlink", False)] + [
            ("resume", "mavlink", True)
        ]
    finally:
        gated.close()
        gcs.close()
        component.close()


def _commands(gated):
    # the run's /mission/command records (the helpers' sink keeps no log: the context does)
    return [
        msg for topic, _, msg in gated.executor.ctx.pending_messages if topic == "/mission/command"
    ]


def _signed(gcs: Gcs, key: SigningKey) -> Gcs:
    install_signing(gcs.mav, key, SigningState())
    gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    return gcs


def test_with_signing_only_signed_commands_are_taken(tmp_path):
    key = SigningKey(bytes(range(32)))
    (tmp_path / "cubix.key").write_bytes(key.secret)
    (tmp_path / "cubix.key").chmod(0o600)
    component = MavlinkComponent(
        "udpin:127.0.0.1:0", system_id=SYSID, signing_key_file=str(tmp_path / "cubix.key")
    )
    gated = GatedRun(tmp_path, component)
    strangers = [Gcs(component.port), _signed(Gcs(component.port), SigningKey(b"\x01" * 32))]
    gcs = None
    try:
        for stranger in strangers:  # unsigned, wrongly signed: no telemetry, no command taken
            stranger.mav.command_long_send(SYSID, 1, m.MAV_CMD_DO_PAUSE_CONTINUE, 0, *[0.0] * 7)
            assert stranger.quiet("HEARTBEAT", 0.4) == [] and not stranger.seen
        assert component.endpoint.bad_packets >= 4
        gcs = _signed(Gcs(component.port), key)
        hb = gcs.recv("HEARTBEAT")
        assert hb.get_signed() and hb.get_srcSystem() == SYSID
        gated.open_on_command()
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == m.MAV_RESULT_ACCEPTED
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 1).result == m.MAV_RESULT_ACCEPTED
        result = gated.finish()
        assert result.outcome is RunOutcome.SUCCEEDED
        # only the signed ground station's commands reached the run
        assert [(c["command"], c["accepted"]) for c in _commands(gated)] == [
            ("pause", True),
            ("resume", True),
        ]
    finally:
        gated.close()
        for c in [*strangers, gcs]:
            if c is not None:
                c.close()
        component.close()
    assert (tmp_path / "cubix.key.component-timestamps.json").exists()  # replays stay refused


def test_mavsdk_sees_the_run_and_safe_stops_it(tmp_path):
    pytest.importorskip("mavsdk", minversion="4.0")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    component = MavlinkComponent("udpin:127.0.0.1:0", system_id=SYSID)
    gated = GatedRun(tmp_path, component)
    try:
        with mavsdk_system(component.port) as system:
            telemetry, action = Telemetry(system), Action(system)
            deadline = time.monotonic() + 3.0
            ned = telemetry.position_velocity_ned()
            while not math.isfinite(ned.position.down_m) and time.monotonic() < deadline:
                time.sleep(0.05)
                ned = telemetry.position_velocity_ned()
            z = gated.executor.ctx.state.position_in_world[2]
            assert 0.14 < z < 0.19 and ned.position.down_m == pytest.approx(-z, abs=1e-6)
            gated.open_on_command()
            action.terminate()  # MAV_CMD_DO_FLIGHTTERMINATION: raises unless ACCEPTED
            result = gated.finish()
            assert result.outcome is RunOutcome.FAILED
            assert result.message == "step up failed: safe stop commanded from mavlink"
            assert gated.executor.ctx.safe_stopped
    finally:
        gated.close()
        component.close()


def test_run_mavlink_end_to_end_a_ground_station_pauses_and_resumes_the_cli_run(tmp_path, capsys):
    """``cubix-mission run --mavlink udpin:127.0.0.1:PORT --realtime`` on the simulator (a
    4.5 s lift): pymavlink pauses the lift for 0.5 s and resumes it; the log has both."""
    import socket

    from cubix_mission.cli import main
    from cubix_mission.log import LogReader
    from tests.conftest import short_mission_file

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    acks: list = []

    def station():
        deadline = time.monotonic() + 20.0
        gcs = Gcs(port)
        try:
            while time.monotonic() < deadline and not any(
                "lift_off started" in t for t in gcs.texts()
            ):
                gcs.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4)
                gcs.quiet("STATUSTEXT", 0.1)
            gcs.quiet("STATUSTEXT", 0.5)  # half a second into the lift
            for param in (0, 1):
                gcs.mav.command_long_send(1, 1, m.MAV_CMD_DO_PAUSE_CONTINUE, 0, param, *[0] * 6)
                acks.append(gcs.recv("COMMAND_ACK", 3.0).result)
                gcs.quiet("HEARTBEAT", 0.5)
        finally:
            gcs.close()

    thread = threading.Thread(target=station, daemon=True)
    thread.start()
    log = tmp_path / "lift.mcap"
    mission = short_mission_file(tmp_path)
    code = main(["run", str(mission), "--log", str(log), "--json", "--realtime", "--mavlink",
                 f"udpin:127.0.0.1:{port}", "--mavlink-sysid", "1",
                 "--reality", "ideal"])  # fmt: skip
    thread.join(10.0)
    assert code == 0
    events = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert events[0]["event"] == "run_started"
    assert (events[0]["mavlink"], events[0]["mavlink_sysid"]) == (f"udpin:127.0.0.1:{port}", 1)
    steps = [(e["name"], e["status"]) for e in events if e["event"] == "step"]
    assert ("lift_off", "paused") in steps and ("lift_off", "resumed") in steps
    assert acks == [m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_ACCEPTED]
    reader = LogReader(log)
    commands = [
        (c["command"], c["source"], c["accepted"]) for _, c in reader.read_topic("/mission/command")
    ]
    assert commands == [("pause", "mavlink", True), ("resume", "mavlink", True)]
    lift = [s for _, s in reader.read_topic("/mission/step") if s["name"] == "lift_off"]
    assert [s["status"] for s in lift] == ["started", "paused", "resumed", "succeeded"]
    paused = lift[2]["t"] - lift[1]["t"]
    assert 0.4 < paused < 1.5


def test_hostile_datagrams_and_bad_commands_are_refused_and_the_run_goes_on(tmp_path):
    """3,000 seeded random datagrams and 200 COMMAND_LONGs with bad parameters: nothing
    reaches the run, each bad command is DENIED, and the station's pause still works."""
    import socket

    component = MavlinkComponent("udpin:127.0.0.1:0", system_id=SYSID)
    gated = GatedRun(tmp_path, component)
    gcs = Gcs(component.port)
    rng = np.random.default_rng(18)
    try:
        gcs.recv("HEARTBEAT")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            for _ in range(3000):
                size = int(rng.integers(0, 300))
                data = bytes(rng.integers(0, 256, size, dtype=np.uint8))
                if size > 10 and rng.random() < 0.5:
                    data = b"\xfd" + data[1:]  # looks like MAVLink 2
                raw.sendto(data, ("127.0.0.1", component.port))
        seen = -1  # the flood read (a full socket buffer drops what comes next)
        while seen != component.endpoint.datagrams:
            seen = component.endpoint.datagrams
            time.sleep(0.2)
        assert seen >= 3000 * 0.5  # most of it arrived (UDP may drop the rest)
        ours, acks = list(_COMMANDS), []
        bad = [math.nan, math.inf, -1.0, 0.5, 2.0, 1e30, -0.25]
        for batch in range(4):
            for i in range(50 * batch, 50 * batch + 50):
                cmd = ours[i % len(ours)]
                gcs.mav.command_long_send(SYSID, 1, cmd, i % 256, bad[i % len(bad)], *rng.random(6))
            deadline = time.monotonic() + 3.0
            while len(acks) < 50 * batch + 50 and time.monotonic() < deadline:
                acks += gcs.quiet("COMMAND_ACK", 0.05)
        assert len(acks) == 200 and {a.result for a in acks} == {m.MAV_RESULT_DENIED}
        gated.open_on_command()
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 0).result == m.MAV_RESULT_ACCEPTED
        assert command(gcs, m.MAV_CMD_DO_PAUSE_CONTINUE, 1).result == m.MAV_RESULT_ACCEPTED
        result = gated.finish()
        assert result.outcome is RunOutcome.SUCCEEDED, result.message
        assert [(c["command"], c["accepted"]) for c in _commands(gated)] == [
            ("pause", True),
            ("resume", True),
        ]
        assert component.handler_errors == 0 and component.endpoint.parse_errors == 0
        assert component.endpoint.bad_packets > 0
    finally:
        gated.close()
        gcs.close()
        component.close()
