"""The run record reads back with pymavlink, survives a kill mid-run, and logs events as JSON."""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass

import numpy as np
import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from swarmgcs.errors import SwarmgcsError  # noqa: E402
from swarmgcs.runtime.recorder import RecorderError, RunRecorder, jsonable  # noqa: E402

T0 = 1_797_000_000.123456  # 2026-12-11 14:40 UTC, UNIX s


def _vehicle(sysid: int) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)


def _gcs() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _traffic(sysid: int):
    """A vehicle's telemetry and the ground station's setpoints: (msg, raw, t_unix_s)."""
    v, g = _vehicle(sysid), _gcs()
    msgs = [
        v.heartbeat_encode(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            157,
            6 << 16,
            mavlink.MAV_STATE_ACTIVE,
        ),
        v.local_position_ned_encode(12345, 1.5, -2.25, -3.0, 0.5, 0.0, -0.125),
        g.set_position_target_local_ned_encode(
            12400,
            sysid,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            0b0000_1111_1111_1000,
            2.0,
            -2.0,
            -3.5,
            0,
            0,
            0,
            0,
            0,
            0,
            0.0,
            0.0,
        ),
        v.local_position_ned_encode(12445, 1.6, -2.2, -3.1, 0.5, 0.1, -0.1),
        g.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0),
    ]
    out = []
    for i, m in enumerate(msgs):
        raw = m.pack(v if m.get_srcSystem() == sysid else g)
        out.append((m, raw, T0 + 0.0213 * i + 1e-6 * i))
    return out


def _read_tlog(path):
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while (m := conn.recv_match(blocking=False)) is not None:
        got.append(m)
    conn.close()
    return got


def _fields(m) -> dict:
    return {k: getattr(m, k) for k in m.get_fieldnames()}


def test_tlog_reads_back_with_mavutil_same_messages_fields_and_timestamps(tmp_path):
    run = tmp_path / "runs" / "2026-12-12T06-30"
    with RunRecorder(run, [1, 2]) as rec:
        traffic = {vid: _traffic(vid) for vid in (1, 2)}
        for i in range(5):  # interleave vehicles the way a run does
            for vid in (1, 2):
                m, raw, t = traffic[vid][i]
                rec.record_mavlink(vid, raw, t)
    for vid in (1, 2):
        got = _read_tlog(run / f"vehicle{vid}.tlog")
        sent = traffic[vid]
        assert [m.get_type() for m in got] == [m.get_type() for m, _, _ in sent]
        assert [m.get_type() for m in got] == [
            "HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED",
            "LOCAL_POSITION_NED", "HEARTBEAT",
        ]  # fmt: skip
        for m_got, (m_sent, raw, t) in zip(got, sent, strict=True):
            assert _fields(m_got) == pytest.approx(_fields(m_sent), rel=1e-7)
            assert m_got.get_msgbuf() == raw  # byte-identical frame
            assert m_got._timestamp == pytest.approx(t, abs=1e-6)
            assert m_got.get_srcSystem() == m_sent.get_srcSystem()  # both directions kept
        assert got[2].target_system == vid and got[4].get_srcSystem() == 255


def test_tlog_format_is_8_byte_big_endian_microseconds_then_the_frame(tmp_path):
    (m, raw, _), *_ = _traffic(3)
    with RunRecorder(tmp_path, [3]) as rec:
        rec.record_mavlink(3, raw, 1_797_000_000.000001)
    data = (tmp_path / "vehicle3.tlog").read_bytes()
    assert data == struct.pack(">Q", 1_797_000_000_000_001) + raw


def test_writes_are_on_disk_before_close_and_a_kill_mid_write_loses_only_the_last_frame(tmp_path):
    rec = RunRecorder(tmp_path, [1])
    traffic = _traffic(1)
    for _, raw, t in traffic[:3]:
        rec.record_mavlink(1, raw, t)
    path = tmp_path / "vehicle1.tlog"
    # Another handle, writer still open (as after a kill): everything written is there.
    assert [m.get_type() for m in _read_tlog(path)] == [
        "HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED",
    ]  # fmt: skip
    # Simulate the kill landing inside the next record: timestamp and half a frame.
    _, raw, t = traffic[3]
    with open(path, "ab") as f:
        f.write(struct.pack(">Q", round(t * 1e6)) + raw[: len(raw) // 2])
    got = _read_tlog(path)
    assert [m.get_type() for m in got] == [
        "HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED",
    ]  # fmt: skip
    assert got[-1]._timestamp == pytest.approx(traffic[2][2], abs=1e-6)
    rec.close()


def test_events_jsonl_is_readable_line_by_line_while_the_recorder_is_open(tmp_path):
    @dataclass(frozen=True)
    class Trigger:
        vehicle: int
        error_m: float

    rec = RunRecorder(tmp_path, [1, 2])
    rec.event("phase", 0.0, phase="takeoff")
    rec.event(
        "trigger",
        12.5,
        vehicle=np.int64(2),
        error_m=np.float32(0.25),
        position_m=np.array([1.0, -2.0, 3.5]),
        held=np.bool_(True),
        detail=Trigger(2, float("nan")),
        ids=(1, 2),
    )
    with open(tmp_path / "events.jsonl", encoding="utf-8") as f:  # writer still open
        lines = f.read().splitlines()
    assert len(lines) == 2
    first, second = (json.loads(line) for line in lines)
    assert first == {"t_s": 0.0, "kind": "phase", "phase": "takeoff"}
    assert list(second)[:2] == ["t_s", "kind"]
    assert second == {
        "t_s": 12.5,
        "kind": "trigger",
        "vehicle": 2,
        "error_m": 0.25,
        "position_m": [1.0, -2.0, 3.5],
        "held": True,
        "detail": {"vehicle": 2, "error_m": None},
        "ids": [1, 2],
    }
    rec.event("done", 60.0)
    with open(tmp_path / "events.jsonl", encoding="utf-8") as f:
        assert json.loads(f.read().splitlines()[-1]) == {"t_s": 60.0, "kind": "done"}
    rec.close()


def test_jsonable_handles_non_finite_and_unknown_values():
    assert jsonable([np.inf, -np.inf, np.nan, 1.5]) == [None, None, None, 1.5]
    assert jsonable(np.array([[1, 2], [3, 4]], dtype=np.int32)) == [[1, 2], [3, 4]]
    assert jsonable({1: b"\x01\xff"}) == {"1": "01ff"}
    assert jsonable(object).startswith("<class")


def test_close_is_idempotent_and_later_writes_raise(tmp_path):
    rec = RunRecorder(tmp_path, [1])
    rec.close()
    rec.close()
    with pytest.raises(RecorderError, match="closed"):
        rec.event("late", 1.0)
    with pytest.raises(RecorderError, match="closed"):
        rec.record_mavlink(1, _traffic(1)[0][1], T0)


def test_a_previous_run_is_never_overwritten(tmp_path):
    with RunRecorder(tmp_path, [1]) as rec:
        rec.event("first", 0.0)
    with pytest.raises(RecorderError, match="already exists: record each run in a new folder"):
        RunRecorder(tmp_path, [1])
    assert (tmp_path / "events.jsonl").read_text().count("\n") == 1


@pytest.mark.parametrize(
    "ids,needle",
    [([1, 1], "distinct"), ([-1], "non-negative"), ([True], "integers"), (["1"], "integers")],
)
def test_bad_vehicle_ids(tmp_path, ids, needle):
    with pytest.raises(RecorderError, match=needle):
        RunRecorder(tmp_path, ids)


def test_folder_that_cannot_be_created_is_a_recorder_error(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(RecorderError, match="cannot create") as info:
        RunRecorder(tmp_path / "file" / "run", [1])
    assert isinstance(info.value, SwarmgcsError)


def test_record_mavlink_rejects_what_is_not_one_whole_frame(tmp_path):
    (_, raw, t), (_, raw2, _), *_ = _traffic(1)
    with RunRecorder(tmp_path, [1]) as rec:
        with pytest.raises(RecorderError, match="no tlog for vehicle 7"):
            rec.record_mavlink(7, raw, t)
        with pytest.raises(RecorderError, match="exactly one whole MAVLink frame"):
            rec.record_mavlink(1, raw[:-1], t)  # a stream chunk cut short
        with pytest.raises(RecorderError, match="exactly one whole MAVLink frame"):
            rec.record_mavlink(1, raw + raw2, t)  # two frames glued together
        with pytest.raises(RecorderError, match="exactly one whole MAVLink frame"):
            rec.record_mavlink(1, b"hello world", t)
        with pytest.raises(RecorderError, match="non-negative UNIX time"):
            rec.record_mavlink(1, raw, float("nan"))
    assert (tmp_path / "vehicle1.tlog").read_bytes() == b""
