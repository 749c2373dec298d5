"""The three pieces as ``swarmgcs fly`` uses them: bytes from a transport, parsed by pymavlink,
recorded both ways, the tlog read back — over loopback UDP with a stand-in vehicle."""

from __future__ import annotations

import os
import time

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from swarmgcs.runtime.recorder import RunRecorder  # noqa: E402
from swarmgcs.runtime.transport import open_transport  # noqa: E402

from .helpers import Sink, eventually, run  # noqa: E402


@pytest.mark.network
@run
async def test_received_and_sent_frames_land_in_one_tlog_that_mavutil_reads(tmp_path):
    rec = RunRecorder(tmp_path / "run", [7])
    parser = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    parser.robust_parsing = True
    received = []

    def on_bytes(data: bytes) -> None:
        for msg in parser.parse_buffer(data) or []:
            rec.record_mavlink(7, msg.get_msgbuf(), time.time())
            received.append(msg)

    gcs = await open_transport("udpin:127.0.0.1:0", on_bytes)
    vehicle_rx = Sink()
    vehicle = await open_transport(f"udpout:127.0.0.1:{gcs.local_address[1]}", vehicle_rx)
    v = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    try:
        hb = v.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 3)
        pos = v.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.0, 0.0, 0.0)
        # Two frames in one datagram: the parser splits them, the recorder stamps each.
        vehicle.send(hb.pack(v) + pos.pack(v))
        await eventually(lambda: len(received) == 2, what="two parsed frames")
        sp = parser.set_position_target_local_ned_encode(
            1010, 7, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x0FF8, 1.5, 2.0, -3.0,
            0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip
        raw = sp.pack(parser)
        gcs.send(raw)
        rec.record_mavlink(7, raw, time.time())
        await eventually(lambda: vehicle_rx.data == raw, what="setpoint at the vehicle")
    finally:
        await vehicle.close()
        await gcs.close()
    # Read while the recorder is still open, as after a crash.
    log = mavutil.mavlink_connection(str(rec.tlog_path(7)))
    types = []
    while (m := log.recv_match(blocking=False)) is not None:
        types.append((m.get_type(), m.get_srcSystem()))
    log.close()
    rec.close()
    assert types == [
        ("HEARTBEAT", 7),
        ("LOCAL_POSITION_NED", 7),
        ("SET_POSITION_TARGET_LOCAL_NED", 255),
    ]
