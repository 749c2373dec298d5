"""MAVLink 2 signing: key install; unsigned, badly signed and replayed traffic dropped, counted."""

from __future__ import annotations

import pytest

from sitl_bridge.mav import mavlink as M
from sitl_bridge.mav import new_codec

from .helpers import Driver, ap_cfg, px4_cfg

KEY = bytes(range(32))
TS0 = 500_000_000_000  # 10 µs units since 2015: some time in 2016, before "now"


def signed_codec(key: bytes = KEY, ts: int = TS0 + 10, link_id: int = 0):
    c = new_codec(255, 190)
    c.signing.secret_key = key
    c.signing.link_id = link_id
    c.signing.timestamp = ts
    c.signing.sign_outgoing = True
    return c


def arm_cmd():
    return M.MAVLink_command_long_message(1, 1, 400, 0, 1, 21196, 0, 0, 0, 0, 0)


@pytest.mark.parametrize("cfg", [px4_cfg, ap_cfg], ids=["px4", "ardupilot"])
def test_signing_drops_unsigned_bad_and_replayed(cfg):
    d = Driver(cfg())
    ap = d.vehicle()
    d.send(M.MAVLink_setup_signing_message(1, 1, KEY, TS0))
    assert ap.signing.active
    # Unsigned command: dropped, counted, no ACK.
    msgs = d.send(arm_cmd())
    assert d.last("COMMAND_ACK", msgs) is None and not ap.armed
    assert ap.counters.unsigned_rejected == 1
    # Wrong key: dropped, counted as a bad signature.
    msgs = d.send(arm_cmd(), codec=signed_codec(key=b"\x01" * 32))
    assert d.last("COMMAND_ACK", msgs) is None and not ap.armed
    assert ap.counters.bad_signature == 1
    # Unsigned setpoint: dropped.
    sp = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 0, 0, -1, 0, 0)
    d.send(sp)
    assert ap.setpoint is None and ap.counters.unsigned_rejected == 2
    # Properly signed: accepted; replies are signed.
    good = signed_codec()
    data = arm_cmd().pack(good)
    msgs = d.send_raw(data)
    ack = d.last("COMMAND_ACK", msgs)
    assert ack is not None and ack.result == 0 and ap.armed
    out = d.sim.receive(0, M.MAVLink_command_long_message(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(good), 0)
    assert out and all(b[2] & M.MAVLINK_IFLAG_SIGNED for _, _, b in out)
    assert not ap.armed
    # Replay of the earlier (validly signed) arm command: rejected.
    before = ap.counters.bad_signature
    msgs = d.send_raw(data)
    assert d.last("COMMAND_ACK", msgs) is None and not ap.armed
    assert ap.counters.bad_signature == before + 1


@pytest.mark.parametrize("cfg", [px4_cfg, ap_cfg], ids=["px4", "ardupilot"])
def test_radio_status_accepted_unsigned(cfg):
    d = Driver(cfg())
    ap = d.vehicle()
    d.send(M.MAVLink_setup_signing_message(1, 1, KEY, TS0))
    d.send(M.MAVLink_radio_status_message(200, 190, 100, 90, 80, 0, 0))
    assert ap.counters.unsigned_rejected == 0 and ap.counters.packets >= 2


def test_signing_key_change_needs_signed_setup_and_zero_key_disables():
    d = Driver(px4_cfg())
    ap = d.vehicle()
    d.send(M.MAVLink_setup_signing_message(1, 1, KEY, TS0))
    d.send(M.MAVLink_setup_signing_message(1, 1, b"\x02" * 32, TS0))  # unsigned: ignored
    assert ap.signing.key == KEY
    good = signed_codec()
    d.send_raw(M.MAVLink_setup_signing_message(1, 1, bytes(32), TS0).pack(good))
    assert not ap.signing.active
    msgs = d.send(arm_cmd())
    assert d.last("COMMAND_ACK", msgs).result == 0
