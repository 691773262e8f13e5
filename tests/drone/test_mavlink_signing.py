"""MAVLink 2 signing: key files; a vehicle with a key drops unsigned and wrongly signed traffic."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from cubix_mission.errors import ConfigError, LinkTimeout
from drone.mavlink import MavlinkLink
from drone.mavlink_protocol import Px4MainMode, mavlink2, open_connection
from drone.mavlink_signing import SigningKey, load_signing_key
from sim.drones import SimDrone, SimDroneConfig
from sim.mavlink_vehicle import SimMavlinkVehicle

m = mavlink2
KEY = bytes(range(1, 33))
OTHER = bytes(range(101, 133))


def test_key_file_forms_and_errors(tmp_path, caplog):
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    raw.chmod(0o600)
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex().upper() + "\n")
    assert load_signing_key(raw) == load_signing_key(hexfile) == SigningKey(KEY)
    assert load_signing_key(raw).secret == KEY
    bad = tmp_path / "short.key"
    bad.write_bytes(b"secret-passphrase")
    with pytest.raises(
        ConfigError, match=r"short.key \(17 bytes\) holds neither 32 raw bytes"
    ) as e:
        load_signing_key(bad)
    assert "secret" not in str(e.value).replace("short.key", "")
    with pytest.raises(ConfigError, match="cannot read MAVLink signing key file"):
        load_signing_key(tmp_path / "missing.key")
    with pytest.raises(ConfigError, match="signing key is 32 bytes, got 5"):
        SigningKey(b"12345")
    text = repr(SigningKey(KEY)) + str(SigningKey(KEY))
    assert KEY.hex() not in text and "hidden" in text


def _gcs(port: int, key: bytes | None):
    conn = open_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True, link_id=1)
    return conn


def _attack(conn, duration: float) -> list[str]:
    """Send arm, takeoff, offboard and setpoints for ``duration``; return the acks seen."""
    acks = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < duration:
        conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 4)
        conn.mav.set_position_target_local_ned_send(
            0, 1, 1, m.MAV_FRAME_BODY_NED, 1479, 0, 0, 0, 1.0, 0, -1.0, 0, 0, 0, 0, 0
        )
        conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, math.nan)
        time.sleep(0.05)
        while (msg := conn.recv_msg()) is not None:
            if msg.get_type() == "COMMAND_ACK":
                acks.append(msg.command)
    return acks


@pytest.fixture
def signed_vehicle():
    v = SimMavlinkVehicle(
        SimDrone(config=SimDroneConfig(land_speed=1.0)),
        signing_key=SigningKey(KEY),
        params={"COM_DISARM_LAND": 0.2},
    ).start()
    yield v
    v.stop()


@pytest.mark.parametrize("key", [None, OTHER], ids=["unsigned", "wrong-key"])
def test_unsigned_and_wrong_key_change_nothing(signed_vehicle, key):
    conn = _gcs(signed_vehicle.port, key)
    try:
        before = signed_vehicle.snapshot()
        acks = _attack(conn, 1.0)
        after = signed_vehicle.snapshot()
        assert acks == []  # dropped before the vehicle saw them
        assert (
            not after["armed"] and after["main_mode"] == before["main_mode"] != Px4MainMode.OFFBOARD
        )
        assert after["setpoints_received"] == 0
        np.testing.assert_array_equal(after["position_in_world"], before["position_in_world"])
    finally:
        conn.close()


def test_same_traffic_signed_with_the_key_arms(signed_vehicle):
    """Control for the test above: the identical commands, correctly signed, take effect."""
    conn = _gcs(signed_vehicle.port, KEY)
    try:
        acks = _attack(conn, 0.5)
        assert m.MAV_CMD_COMPONENT_ARM_DISARM in acks
        assert signed_vehicle.snapshot()["armed"]
        assert signed_vehicle.snapshot()["setpoints_received"] > 0
    finally:
        conn.close()


def test_link_with_right_key_flies_wrong_key_is_refused(signed_vehicle, tmp_path):
    wrong, right = tmp_path / "wrong.key", tmp_path / "right.key"
    wrong.write_bytes(OTHER)
    right.write_bytes(KEY)
    url = f"udpout:127.0.0.1:{signed_vehicle.port}"
    bad = MavlinkLink(url, signing_key_file=wrong, connect_timeout=1.5)
    with pytest.raises(LinkTimeout, match="another key stays silent: check the key"):
        bad.connect()  # the vehicle never answers a peer that has not proven the key
    assert not signed_vehicle.snapshot()["armed"]
    # a generous bound: it only matters when the link fails (a loaded machine answers late)
    link = MavlinkLink(url, signing_key_file=right, connect_timeout=10.0, takeoff_height=0.5)
    link.connect()
    try:
        link.takeoff()
        assert signed_vehicle.snapshot()["position_in_world"][2] == pytest.approx(0.5, abs=0.08)
        link.land()
        assert not signed_vehicle.snapshot()["armed"]
    finally:
        link.close()
