"""`swarmgcs fly` publishes every vehicle's state and the topology on Zenoh (issue 6, Done when 1).

An independent subscriber on its own Zenoh session (peer, multicast scouting and gossip off,
127.0.0.1 only) listens; `fly` connects to it with ``--zenoh-connect`` and listens itself on
another loopback port given with ``--zenoh-listen``. The samples are decoded with plain
``struct`` calls from the byte layout in docs/bus.md, not with the project's codec.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import threading
import zlib

import numpy as np
import pytest

from swarmgcs.bus.zenoh_bus import ZenohConfig, open_session

from ..bus.helpers import assert_loopback_only, free_port
from ..mission_text import clear, hovering, short, tolerant, write_variant
from .test_fly_network import ENV, _offset

pytestmark = [pytest.mark.network, pytest.mark.slow]

STATE = struct.Struct("<2sBBIHBIdffffffffffff")  # docs/bus.md, "Byte layout, version 1"


def test_fly_publishes_every_vehicle_state_at_the_control_rate(tmp_path):
    # The tunnel's first half, clear, holding at the goal, with a 2 s setpoint timeout
    # (tests/mission_text.py says why), flown in lock step as fast as it goes (--speedup max): at
    # speedup 4 in real time one suite run at load 4 fell 17 samples short of the count asserted
    # below (missed ticks); granted time has none.
    clear_yaml = write_variant(tmp_path, "clear.yaml", clear, tolerant, short, hovering)
    port_sub, port_gcs = free_port(), free_port()
    cfg = ZenohConfig(listen_endpoints=(f"tcp/127.0.0.1:{port_sub}",))
    assert_loopback_only(cfg)
    session = open_session(cfg)
    got: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(s) -> None:
        with lock:
            got.append((str(s.key_expr), s.payload.to_bytes()))

    subs = [
        session.declare_subscriber("swarmgcs/tunnel/uav/*/state", on_sample),
        session.declare_subscriber("swarmgcs/tunnel/topology", on_sample),
    ]
    out = tmp_path / "run"
    try:
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "swarmgcs",
                "fly",
                str(clear_yaml),
                "--speedup",
                "max",
                "--json",
                "--quiet",
                "--out",
                str(out),
                "--port-offset",
                str(_offset()),
                "--zenoh-connect",
                f"tcp/127.0.0.1:{port_sub}",
                "--zenoh-listen",
                f"tcp/127.0.0.1:{port_gcs}",
            ],
            capture_output=True,
            text=True,
            timeout=240,
            env=ENV,
        )
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(proc.stdout)
    assert metrics["reached_goal"]
    # The Zenoh config the ground station used: loopback only (scouting is off in every config built).
    bus_event = next(json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines() if '"kind":"bus"' in ln)
    assert bus_event["listen"] == [f"tcp/127.0.0.1:{port_gcs}"]
    assert bus_event["connect"] == [f"tcp/127.0.0.1:{port_sub}"]

    sid = zlib.crc32(b"tunnel")
    per: dict[int, list[tuple]] = {}
    topologies = 0
    for key, data in got:
        if key.endswith("/topology"):
            magic, version, kind, swarm = struct.unpack_from("<2sBBI", data)
            seq, t_s, lam2, n = struct.unpack_from("<IddH", data, 8)
            assert (magic, version, kind, swarm, n) == (b"SG", 1, 2, sid, 5)
            assert len(data) == 30 + 2 * n + 2 * ((n * n + 7) // 8)
            ids = struct.unpack_from(f"<{n}H", data, 30)
            assert ids == (1, 2, 3, 4, 5) and lam2 > 0.0  # connected
            topologies += 1
            continue
        assert len(data) == 71
        f = STATE.unpack(data)
        magic, version, kind, swarm, vid, flags, seq, t_s = f[:8]
        assert (magic, version, kind, swarm) == (b"SG", 1, 1, sid)
        assert key == f"swarmgcs/tunnel/uav/{vid}/state"
        assert flags == (1 if vid == 3 else 0)  # UAV 3 leads the tunnel mission
        per.setdefault(vid, []).append((seq, t_s, np.array(f[8:11])))
    assert sorted(per) == [1, 2, 3, 4, 5]
    assert topologies >= 2  # the first evaluation and at least one 10 s re-evaluation
    rate = 1.0 / 0.02  # the mission's control rate, Hz
    for vid, samples in per.items():
        seq = np.array([s[0] for s in samples])
        t = np.array([s[1] for s in samples])
        assert (np.diff(seq) > 0).all() and (np.diff(t) > 0).all()  # in order, none repeated
        lost = (seq[-1] - seq[0] + 1) - len(seq)
        assert lost <= 0.01 * len(seq), f"vehicle {vid}: {lost} of {len(seq)} samples lost on loopback"
        # At the control rate in mission time: the ticks are 20 ms apart (a late tick is a
        # counted deadline miss and widens one gap; it cannot move the median).
        assert np.median(np.diff(t)) == pytest.approx(1.0 / rate, rel=0.1)
        assert len(t) >= 0.9 * rate * (t[-1] - t[0]) - 1
        z = np.array([s[2][2] for s in samples])
        assert z.max() > 15.0  # the positions are real flight states, not zeros
