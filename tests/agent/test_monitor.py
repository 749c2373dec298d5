"""`swarmgcs fly --monitor` supervises five agents: it sees them all on the bus, and its stop
(SIGTERM here, as Ctrl+C) has every agent bring its vehicle to the safe stop, then land."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest

from swarmgcs.bus.codec import (
    COMMAND_SAFE_STOP,
    Command,
    DecodeError,
    decode_command,
    encode_command,
    swarm_id,
)
from swarmgcs.runtime.local_swarm import ENV, LocalSwarm

from ..bus.helpers import free_port
from ..gcs.test_fly_network import _tlog_messages
from .test_agents_network import IDS, _offset


def test_the_command_message_round_trips_and_anything_else_is_dropped():
    sid = swarm_id("tunnel")
    data = encode_command(sid, Command(7, 12.5, COMMAND_SAFE_STOP, 0))
    assert len(data) == 23
    c = decode_command(data, sid)
    assert (c.seq, c.t_s, c.command, c.target) == (7, 12.5, COMMAND_SAFE_STOP, 0)
    assert c.addresses(3) and Command(0, 0.0, COMMAND_SAFE_STOP, 2).addresses(2)
    assert not Command(0, 0.0, COMMAND_SAFE_STOP, 2).addresses(3)
    with pytest.raises(DecodeError) as e:
        decode_command(data, swarm_id("other"))
    assert e.value.reason == "foreign_swarm"
    with pytest.raises(DecodeError) as e:
        decode_command(data[:20] + bytes([9]) + data[21:], sid)  # an unknown command
    assert e.value.reason == "malformed"
    with pytest.raises(DecodeError):
        decode_command(data[:-1], sid)


@pytest.mark.network
@pytest.mark.slow
def test_monitor_sees_every_agent_and_its_stop_lands_them(clear_tolerant_yaml, tmp_path):
    swarm = LocalSwarm(clear_tolerant_yaml, IDS, 2.0, _offset(), tmp_path)
    mon_out = tmp_path / "monitor"
    mon = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "swarmgcs",
            "fly",
            str(clear_tolerant_yaml),
            "--monitor",
            "--out",
            str(mon_out),
            "--zenoh-listen",
            f"tcp/127.0.0.1:{free_port()}",
            *[a for e in swarm.endpoints() for a in ("--zenoh-connect", e)],
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    try:
        deadline = time.monotonic() + 150
        seen = {}
        while time.monotonic() < deadline:  # every vehicle airborne at its staging altitude, on the bus
            log = mon_out / "monitor.jsonl"
            lines = log.read_text().splitlines() if log.exists() else []
            status = [json.loads(ln) for ln in lines if '"kind": "status"' in ln]
            if status:
                seen = status[-1]["vehicles"]
                if len(seen) == 5 and all(v["p_m"][2] > 15.0 and v["age_wall_s"] < 1.0 for v in seen.values()):
                    break
            time.sleep(0.2)
        else:
            pytest.fail(f"the monitor never saw all five vehicles airborne: {seen}")
        assert sum(v["leader"] for v in seen.values()) == 1 and seen["3"]["leader"]
        mon.send_signal(signal.SIGTERM)
        out, err = mon.communicate(timeout=60)
        assert mon.returncode == 143, err
        assert "safe stop commanded" in out and "5/5 heard" in out
        res = swarm.wait(120)
    finally:
        if mon.poll() is None:
            mon.kill()
        swarm.close()
    for vid, (rc, _m, err) in res.items():
        assert rc == 143 and "safe stop commanded on the bus" in err, (vid, err[-1500:])
        tlog = tmp_path / f"uav{vid}" / f"vehicle{vid}.tlog"
        acks = [a for a in _tlog_messages(tlog, ["COMMAND_ACK"]) if a.command == 176 and a.get_srcSystem() == vid]
        assert [a.result for a in acks[-2:]] == [0, 0]  # hold accepted, then land accepted
        beats = [h for h in _tlog_messages(tlog, ["HEARTBEAT"]) if h.get_srcSystem() == vid]
        last = beats[-1].custom_mode
        assert (last >> 16) & 0xFF == 4 and (last >> 24) & 0xFF == 6, f"vehicle {vid} not in AUTO.LAND"
