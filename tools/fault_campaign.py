#!/usr/bin/env python3
"""Faults survived (issue 15 part 5): the campaign whose figures docs/decisions.md quotes.

In memory (the ground station's runner against the emulator's sans-IO swarm, simulated time,
the faults through the emulator's own ``LinkFaults``), on the article's mission (15 obstacles,
world seed 42, landing at the end), for PX4 and ArduPilot:

- ``loss``: 30 % loss on every link both ways, fault seeds 0..N-1, beside a clean flight:
  completed, contacts, follower p50/p90, setpoints per second, failsafes;
- ``outage``: vehicle ``1 + seed % 5``'s link down both ways for 3 s, 40 s into the formation
  phase (mid-tunnel), under the same loss: completed, contacts, how fast it rejoins its slot;
- ``kill``: the ground station stops (SIGKILL, sans-IO: never stepped again, nothing more sent)
  40 s into the formation phase: each vehicle's failsafe time, mode, speed and drift 15 s on;
- ``garbage``: a flight with a garbage datagram before every real one (no loss);
- ``fuzz``: 100,000 random and mutated datagrams into the link and its tlog;
- ``process``: one real-process check per autopilot: ``sitl-bridge --lockstep --speedup 1`` and
  ``swarmgcs fly --connect ... --lockstep`` apart, ``os.kill(fly, SIGKILL)`` mid-tunnel, then
  the emulator's own telemetry on the vehicles' links (mode, speed) for 12 s.

    python3 tools/fault_campaign.py --seeds 5 --jobs 2 [--only loss,outage] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

MISSION = ROOT / "missions" / "tunnel.yaml"
PERSONALITIES = ("px4", "ardupilot")
LOSS = 0.3
OUTAGE_AFTER_S, OUTAGE_S = 40.0, 3.0
KILL_AFTER_S, KILL_WATCH_S = 40.0, 15.0
FUZZ_DATAGRAMS = 100_000
#: The real-process check listens this long (wall s, the emulator at speedup 1) after the kill.
LISTEN_S = 12.0
SECTIONS = ("loss", "outage", "kill", "garbage", "fuzz", "process")


def _mission() -> Any:
    from swarmgcs.mission import load_mission

    return load_mission(MISSION)


def _lossy(personality: str, loss: float, seed: int, outage: bool, garbage: int) -> dict[str, Any]:
    from tests.gcs.fault_flights import lossy_flight

    t0 = time.process_time()
    vehicle = 1 + seed % 5
    r = lossy_flight(
        _mission(),
        personality,
        loss,
        seed=seed,
        outage=(vehicle, OUTAGE_AFTER_S, OUTAGE_S) if outage else None,
        garbage_per_datagram=garbage,
    )
    r.pop("events")
    r["cpu_s"] = time.process_time() - t0
    return r


def _killed(personality: str) -> dict[str, Any]:
    from tests.gcs.fault_flights import killed_flight

    return killed_flight(_mission(), personality, KILL_AFTER_S, KILL_WATCH_S)


def _fuzz(seed: int) -> dict[str, Any]:
    from swarmgcs.runtime.recorder import RunRecorder
    from tests.gcs.fault_flights import fuzz_link

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d, RunRecorder(Path(d) / "run", [1]) as rec:
        r = fuzz_link(FUZZ_DATAGRAMS, seed, recorder=rec)
    r["wall_s"] = time.perf_counter() - t0
    r["exceptions"] = 0  # fuzz_link raises on the first; reaching here means none escaped
    return r


# --- the real-process check --------------------------------------------------------------
def _free_offset() -> int:
    return random.randrange(50, 90) * 100 + random.randrange(0, 50)


def _wait_mid_tunnel(events: Path, proc: subprocess.Popen, after_s: float, limit_wall_s: float) -> float:
    """Mission time of the first event ``after_s`` into the formation phase (the file is polled:
    it is the event that is waited for, not a time)."""
    deadline = time.monotonic() + limit_wall_s
    start = None
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"fly exited with {proc.returncode} before mid-tunnel")
        if events.exists():
            for line in events.read_text().splitlines():
                try:
                    e = json.loads(line)
                except ValueError:
                    continue  # a line being written
                if e.get("kind") == "phase" and e.get("phase") == "formation":
                    start = e["t_s"]
                if start is not None and e["t_s"] >= start + after_s:
                    return float(e["t_s"])
        time.sleep(0.05)
    raise RuntimeError("the flight never got mid-tunnel")


def _kill_times(run: Path) -> list[float]:
    """Per vehicle, its own clock (time_boot) in the last LOCAL_POSITION_NED the killed ground
    station logged: when it died, to one telemetry period (its tlog is written unbuffered)."""
    from pymavlink import mavutil

    out = []
    for vid in range(1, 6):
        conn = mavutil.mavlink_connection(str(run / f"vehicle{vid}.tlog"))
        last = math.nan
        while (msg := conn.recv_match(type="LOCAL_POSITION_NED")) is not None:
            if msg.get_srcSystem() == vid:
                last = msg.time_boot_ms * 1e-3
        out.append(last)
    return out


def _listen(personality: str, offset: int, seconds: float, run: Path) -> list[dict[str, Any]]:
    """Each vehicle's telemetry on its primary link after the ground station died: PX4's
    offboard link streams to its fixed port (bound here now), ArduPilot's SERIAL0 takes this new
    TCP client, asked for LOCAL_POSITION_NED (a command: no setpoint, no heartbeat is sent).

    The failsafe's moment, on the vehicle's clock from ``killed_at``: PX4's STATUSTEXT "Failsafe
    activated" (sent on links that have had a GCS), if it came after the listener was up;
    otherwise (and for ArduPilot, which says nothing when GUID_TIMEOUT brakes it) the first
    sample 0.15 m/s slower than the fastest since the kill (the stops decelerate at about
    0.6 m/s², so that is ~0.25 s late). ``run``: the killed flight's folder (its tlogs, read
    after listening, give the kill's moment on each vehicle's clock)."""
    from pymavlink import mavutil

    from sitl_bridge import emulator_urls
    from swarmgcs.autopilots import strategy_for

    strategy = strategy_for(12 if personality == "px4" else 3, _mission().autopilot, "listen")
    conns = []
    for url in emulator_urls(personality, 5, offset):
        kind, host, port = url.split(":")
        conn = mavutil.mavlink_connection(f"{'udpin' if kind == 'udpin' else 'tcp'}:{host}:{port}", source_system=254)
        conns.append(conn)
    samples: list[list[tuple[float, float]]] = [[] for _ in conns]
    modes: list[list[str]] = [[] for _ in conns]
    texts: list[list[tuple[float, str]]] = [[] for _ in conns]
    asked = [False] * len(conns)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        idle = True
        for i, conn in enumerate(conns):
            msg = conn.recv_match(blocking=False)
            if msg is None:
                continue
            idle = False
            kind = msg.get_type()
            t = samples[i][-1][0] if samples[i] else math.nan
            if personality == "ardupilot" and not asked[i] and kind == "HEARTBEAT":
                conn.mav.command_long_send(i + 1, 1, 511, 0, 32, 20_000, 0, 0, 0, 0, 0)  # 50 Hz
                asked[i] = True
            if kind == "LOCAL_POSITION_NED":
                samples[i].append((msg.time_boot_ms * 1e-3, math.hypot(msg.vx, msg.vy, msg.vz)))
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                name = strategy.mode_name(msg.custom_mode)
                if not modes[i] or modes[i][-1] != name:
                    modes[i].append(name)
            elif kind == "STATUSTEXT":
                texts[i].append((t, msg.text))
        if idle:
            time.sleep(0.002)
    for conn in conns:
        conn.close()
    killed_at = _kill_times(run)
    out = []
    for i in range(len(conns)):
        s, k = samples[i], killed_at[i]
        fs = next((t for t, text in texts[i] if "Failsafe activated" in text), math.nan)
        told = math.isfinite(fs)
        if not told:
            fastest = 0.0
            for t, v in s:
                fastest = max(fastest, v)
                if v < fastest - 0.15:
                    fs = t
                    break
        still = next((t for t, v in s if v < 0.1 and t >= fs), math.nan)
        out.append(
            {
                "vehicle": i + 1,
                "samples": len(s),
                "first_sample_after_kill_s": (s[0][0] - k) if s else math.nan,
                "speed_first_mps": s[0][1] if s else math.nan,
                "failsafe_after_kill_s": fs - k,
                "failsafe_from": "STATUSTEXT" if told else "deceleration",
                "still_after_kill_s": still - k,
                "speed_end_mps": s[-1][1] if s else math.nan,
                "modes": modes[i],
                "texts": [text for _, text in texts[i]],
            }
        )
    return out


def _process_kill(personality: str) -> dict[str, Any]:
    from sitl_bridge import emulator_urls

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    offset = _free_offset()
    with tempfile.TemporaryDirectory() as d:
        emu_cmd = [sys.executable, "-m", "sitl_bridge", "--mission", str(MISSION), "--personality", personality]
        emu_cmd += ["--speedup", "1", "--port-offset", str(offset), "--lockstep", "--ekf-origin-delay-s", "5"]
        emu = subprocess.Popen(emu_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        fly = None
        try:
            out = Path(d) / "run"
            cmd = [sys.executable, "-m", "swarmgcs", "fly", str(MISSION), "--speedup", "max", "--quiet"]
            cmd += ["--out", str(out), "--lockstep", "--port-offset", str(offset), "--personality", personality]
            for url in emulator_urls(personality, 5, offset):
                cmd += ["--connect", url]
            fly = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
            t_kill = _wait_mid_tunnel(out / "events.jsonl", fly, KILL_AFTER_S, 600.0)
            os.kill(fly.pid, signal.SIGKILL)
            fly.wait(10)
            rows = _listen(personality, offset, LISTEN_S, out)
        finally:
            if fly is not None and fly.poll() is None:
                fly.kill()
            emu.send_signal(signal.SIGTERM)
            emu.wait(20)
    return {"personality": personality, "kill_mission_s": t_kill, "fly_status": fly.returncode, "vehicles": rows}


# --- the campaign ------------------------------------------------------------------------
def _summary_lossy(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def spread(key: str) -> list[float] | None:
        xs = [r[key] for r in rows if r.get(key) is not None]
        return [round(min(xs), 3), round(float(sorted(xs)[len(xs) // 2]), 3), round(max(xs), 3)] if xs else None

    return {
        "runs": len(rows),
        "completed": sum(r["completed"] for r in rows),
        "contacts": sum(len(r["crashed"]) + (r.get("collisions") or 0) for r in rows),
        "p50_m (min, median, max)": spread("formation_error_p50_m"),
        "p90_m": spread("formation_error_p90_m"),
        "formation setpoints/s per vehicle": spread("setpoint_rate_hz"),
        "measured loss": spread("measured_loss_mean"),
        "vehicle failsafes": [r["vehicle_failsafes"] for r in rows],
        "runner saw a failsafe and waited": [r["failsafes"] for r in rows],
        "rejoin_s": spread("rejoin_s"),
        "rejoin peak error m": spread("rejoin_peak_error_m"),
        "mission_time_s": spread("mission_time_s"),
        "cpu_s per flight": spread("cpu_s"),
        "failed": [(r["seed"], r["error"]) for r in rows if not r["completed"]],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="fault seeds per personality (loss, outage)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated subset of {', '.join(SECTIONS)}")
    ap.add_argument("--json", type=Path, default=None, help="also write every run's figures here")
    args = ap.parse_args(argv)
    only = set(args.only.split(","))
    results: dict[str, Any] = {"load_before": os.getloadavg(), "started_utc": time.strftime("%H:%M:%S", time.gmtime())}
    t0 = time.monotonic()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        jobs: dict[tuple[str, str], list[Any]] = {}
        for p in PERSONALITIES:
            if "loss" in only:
                jobs[("clean", p)] = [pool.submit(_lossy, p, 0.0, 0, False, 0)]
                jobs[("loss", p)] = [pool.submit(_lossy, p, LOSS, s, False, 0) for s in range(args.seeds)]
            if "outage" in only:
                jobs[("outage", p)] = [pool.submit(_lossy, p, LOSS, s, True, 0) for s in range(args.seeds)]
            if "garbage" in only:
                jobs[("garbage", p)] = [pool.submit(_lossy, p, 0.0, 0, False, 1)]
            if "kill" in only:
                jobs[("kill", p)] = [pool.submit(_killed, p)]
        if "fuzz" in only:
            jobs[("fuzz", "link")] = [pool.submit(_fuzz, 15)]
        for (section, p), futures in jobs.items():
            rows = [f.result() for f in futures]
            for r in rows:
                if "measured_loss" in r:
                    r["measured_loss_mean"] = sum(r["measured_loss"]) / len(r["measured_loss"])
            key = f"{section}/{p}"
            if section in ("clean", "loss", "outage", "garbage"):
                results[key] = {"summary": _summary_lossy(rows), "runs": rows}
            else:
                results[key] = rows
            print(key, json.dumps(results[key].get("summary", rows) if isinstance(results[key], dict) else rows))
            sys.stdout.flush()
    if "process" in only:  # one at a time: each owns its ports and both cores
        for p in PERSONALITIES:
            results[f"process/{p}"] = r = _process_kill(p)
            print(f"process/{p}", json.dumps(r))
    results["load_after"] = os.getloadavg()
    results["wall_s"] = time.monotonic() - t0
    print("load", results["load_before"], results["load_after"], "wall_s", round(results["wall_s"], 1))
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
