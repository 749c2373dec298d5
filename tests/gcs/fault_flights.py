"""Faults survived (issue 15 part 5): the flights and the fuzz, with what they measure.

Shared by ``tests/gcs/test_faults.py`` (short, seeded, in memory) and ``tools/fault_campaign.py``
(the full mission, many seeds, 100,000 datagrams). Everything here is sans-IO: the ground
station's :class:`~swarmgcs.flight.runner.FlightRunner` against the emulator's ``SwarmSim``
(:class:`~tests.gcs.harness.InMemoryFlight`), on simulated time, the faults through the
emulator's own :class:`~sitl_bridge.faults.LinkFaults`.
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_bridge.config import FaultConfig, LinkFault, LinkFaultRule
from swarmgcs.flight.outcome import Outcome
from swarmgcs.mavlink.link import VehicleLink
from swarmgcs.mission.schema import Mission
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.world.frames import GeoOrigin

from .harness import InMemoryFlight

#: A follower has rejoined once it is back within the trigger's base threshold of its slot
#: (Table 1 δ_base, 0.5 m): the error the event trigger itself lets a vehicle carry.
REJOIN_M = 0.5
#: Faster than this (m/s) a vehicle is still moving, not braked or holding.
STILL_MPS = 0.1


def short_clear(mission: Mission, finish: str = "hold") -> Mission:
    """The tests' variant: no obstacles, a 30 m tunnel with a 5 m bend (the article's: 80 m,
    20 m) and ``finish`` after the goal: about 40 s of formation flight instead of 80 s, and no
    landing (``hold``) unless asked; the campaign flies the full mission."""
    return replace(
        mission,
        obstacles=replace(mission.obstacles, bands=()),
        tunnel=replace(mission.tunnel, end_m=(40.0, 0.0, 20.0), bend_m=5.0),
        autopilot=replace(mission.autopilot, finish=finish),  # type: ignore[arg-type]
    )


# --- garbage -----------------------------------------------------------------------------
def mutate(rng: random.Random, data: bytes) -> bytes:
    """One mutation of a real datagram: bit flips, truncation, a splice, inserted or deleted
    bytes, a duplicate of a packet inside it, or junk around it."""
    d = bytearray(data)
    kind = rng.randrange(7)
    if kind == 0 and d:
        for _ in range(rng.randint(1, 4)):
            d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
    elif kind == 1 and d:
        d = d[: rng.randrange(len(d))]
    elif kind == 2 and len(d) > 2:
        cut = rng.randrange(1, len(d))
        d = d[cut:] + d[:cut]
    elif kind == 3:
        at = rng.randrange(len(d) + 1)
        d[at:at] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
    elif kind == 4 and len(d) > 1:
        at = rng.randrange(len(d))
        del d[at : at + rng.randint(1, 8)]
    elif kind == 5:
        d = d + d  # a duplicate: both copies are genuine packets
    else:
        d = bytearray(bytes(rng.randrange(256) for _ in range(rng.randint(0, 6)))) + d + b"\xfd" * rng.randint(0, 3)
    return bytes(d)


def random_bytes(rng: random.Random) -> bytes:
    """Noise, sometimes starting like a MAVLink 2 frame (0xFD) so the parser tries it."""
    n = rng.randint(0, 120)
    head = b"\xfd" if rng.random() < 0.5 else b""
    return head + bytes(rng.randrange(256) for _ in range(n))


_FUZZED_TYPES = (
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT",
    "HOME_POSITION",
    "GPS_GLOBAL_ORIGIN",
    "EXTENDED_SYS_STATE",
    "SYS_STATUS",
    "STATUSTEXT",
    "TIMESYNC",
    "COMMAND_ACK",
    "PARAM_VALUE",
)
_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 1e-45)


def _random_value(rng: random.Random, ftype: str) -> Any:
    if ftype in ("float", "double"):
        return rng.choice(_FLOATS) if rng.random() < 0.3 else rng.uniform(-1e4, 1e4)
    if ftype == "char":
        return bytes(rng.randrange(256) for _ in range(rng.randint(0, 60)))
    lo, hi = _INT_RANGES[ftype]
    return rng.choice((lo, hi, 0)) if rng.random() < 0.3 else rng.randint(lo, hi)


def random_message(rng: random.Random, mav: Any) -> bytes:
    """A well-formed packet from the vehicle (valid CRC) of a type the link handles, every field
    random (NaN, infinities, extremes included): what a spoofer or a corrupt sender could say."""
    name = rng.choice(_FUZZED_TYPES)
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    values = []
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
        alen = lengths[fname]
        if alen and ftype != "char":
            values.append([_random_value(rng, ftype) for _ in range(alen)])
        else:
            values.append(_random_value(rng, ftype))
    try:
        return bytes(cls(*values).pack(mav))
    except Exception:  # noqa: BLE001 - a value pymavlink cannot pack: send noise instead
        return random_bytes(rng)


def _corpus() -> tuple[list[bytes], Any]:
    """Genuine packets of vehicle 1 to mutate, and its encoder."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [
        mav.heartbeat_encode(2, 12, 157, 6 << 16, 4),
        mav.local_position_ned_encode(1000, 1.0, 2.0, -20.0, 0.5, 0.1, 0.0),
        mav.global_position_int_encode(1000, 473977420, 85455940, 508000, 20000, 50, 10, 0, 0),
        mav.extended_sys_state_encode(0, 2),
        mav.sys_status_encode(*([0] * 3), 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0),
        mav.statustext_encode(6, b"Takeoff detected"),
        mav.timesync_encode(0, 123456789),
        mav.command_ack_encode(176, 0, 0, 0, 255, 190),
        mav.param_value_encode(b"COM_OF_LOSS_T", 1.0, 9, 1000, 3),
        mav.gps_global_origin_encode(473977420, 85455940, 488000),
        mav.home_position_encode(473977420, 85455940, 488000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0),
    ]
    return [bytes(m.pack(mav)) for m in msgs], mav


def fuzz_link(count: int, seed: int, recorder: Any = None) -> dict[str, Any]:
    """``count`` datagrams into one bound :class:`VehicleLink` (what ``FlightRunner.receive``
    calls): a third random noise, a third mutated genuine packets, a third well-formed packets
    with random fields. With ``recorder`` (a ``RunRecorder`` holding vehicle 1) every decoded
    message also goes to its tlog, as ``FlightSession.feed`` does. Returns what was fed, what
    decoded, and whether the link still works."""
    rng = random.Random(seed)
    corpus, mav = _corpus()
    mission_origin = GeoOrigin(47.397742, 8.545594, 488.0, 0.0)
    link = VehicleLink("fuzz:1", mission_origin)
    link.receive(corpus[0] + corpus[-2], 0.0, datagram=True)  # bound to vehicle 1, origin known
    fed = decoded = 0
    for k in range(count):
        which = k % 3
        data = random_bytes(rng) if which == 0 else mutate(rng, rng.choice(corpus)) if which == 1 else None
        if data is None:
            data = random_message(rng, mav)
        fed += len(data)
        msgs = link.receive(data, 1.0 + k * 1e-3, datagram=rng.random() < 0.8)
        decoded += len(msgs)
        if recorder is not None:
            for msg in msgs:
                recorder.record_mavlink(1, bytes(msg.get_msgbuf()), 1.0 + k * 1e-3)
        link.poll(1.0 + k * 1e-3)
    t = link.telemetry
    finite = t.position_ned is None or (
        t.velocity_ned is not None and bool(np.isfinite(t.position_ned).all() and np.isfinite(t.velocity_ned).all())
    )
    # the link still reads a genuine sample, in the frame of the genuine origin
    after = 1.0 + count * 1e-3 + 1.0
    link.receive(b"\x00" * 3, after, datagram=True)  # any partial stream frame is dropped
    link.receive(mav.local_position_ned_encode(5000, 3.0, 4.0, -20.0, 1.0, 0.0, 0.0).pack(mav), after, datagram=True)
    p, v = link.state_m()
    return {
        "datagrams": count,
        "bytes": fed,
        "decoded": decoded,
        "bad_frames": link.codec.bad_frames,
        "implausible": link.implausible,
        "telemetry_finite": finite,
        "origin_kept": link.telemetry.origin == (47.397742, 8.545594, 488.0),
        "reads_after": (p.round(3).tolist(), v.round(3).tolist()),
    }


# --- flights -----------------------------------------------------------------------------
def lossy_faults(loss: float, seed: int) -> FaultConfig:
    """``loss`` on every link in both directions (one rule: vehicle, link and direction any)."""
    return FaultConfig((LinkFaultRule(LinkFault(loss=loss)),), seed=seed)


def interleave_garbage(flight: InMemoryFlight, seed: int, per_datagram: int) -> dict[str, int]:
    """Before every datagram the runner receives, ``per_datagram`` garbage ones (mutations of it
    or noise) on the same link. Returns the counter the flight fills."""
    rng = random.Random(seed)
    counts = {"garbage": 0}
    receive = flight.runner.receive

    def noisy(index: int, data: bytes, now_s: float, datagram: bool = False) -> list[Any]:
        for _ in range(per_datagram):
            junk = mutate(rng, data) if rng.random() < 0.5 else random_bytes(rng)
            receive(index, junk, now_s, datagram=True)
            counts["garbage"] += 1
        return receive(index, data, now_s, datagram)

    flight.runner.receive = noisy  # type: ignore[method-assign]
    return counts


def _rejoin(tr: Any, start_s: float, vehicle: int, back_s: float) -> tuple[float | None, float]:
    """Seconds from ``back_s`` (the link back) until vehicle index ``vehicle`` is within
    :data:`REJOIN_M` of its slot, and its largest error between the two; ``tr`` the formation
    phase's trajectory, begun at mission time ``start_s``. The first tick after ``back_s`` is
    skipped: its state is still the outage's prediction."""
    tr = tr.view()
    t = tr.t + start_s
    err = np.linalg.norm(tr.p_d[:, vehicle] - tr.p[:, vehicle], axis=-1)
    after = np.flatnonzero(t >= back_s)[1:]
    if not len(after):
        return None, math.nan
    back = after[err[after] < REJOIN_M]
    if not len(back):
        return None, float(err[after].max())
    return float(t[back[0]] - back_s), float(err[after[0] : back[0] + 1].max())


def lossy_flight(
    mission: Mission,
    personality: str,
    loss: float = 0.3,
    seed: int = 0,
    outage: tuple[int, float, float] | None = None,
    garbage_per_datagram: int = 0,
    world_seed: int = 42,
    max_s: float = 500.0,
) -> dict[str, Any]:
    """Fly ``mission`` through ``loss`` on every link both ways; what it measured.

    ``outage`` = (sysid, after_s, duration_s): that vehicle's link down both ways for
    ``duration_s``, ``after_s`` into the formation phase (mid-tunnel). ``garbage_per_datagram``:
    garbage datagrams the runner receives before each real one (:func:`interleave_garbage`)."""
    f = InMemoryFlight(mission, seed=world_seed, personality=personality, faults=lossy_faults(loss, seed))
    garbage = interleave_garbage(f, seed, garbage_per_datagram) if garbage_per_datagram else {"garbage": 0}
    window: tuple[int, float, float] | None = None
    if outage is not None:
        f.run(max_s, until=lambda fl: fl.runner.phase == "formation")
        window = (outage[0], f.now_s + outage[1], outage[2])
        f.add_outage(outage[0] - 1, window[1], window[1] + window[2])
    f.run(max_s)
    r = f.runner
    out: dict[str, Any] = {
        "personality": personality,
        "loss": loss,
        "seed": seed,
        "outcome": r.outcome.name if r.outcome else None,
        "error": r.error,
        "reached_goal": r.reached_goal,
        "crashed": [ap.crash_reason for ap in f.sim.vehicles if ap.crashed],
        "dropped": f.faults.dropped,
        "passed": f.faults.passed,
        "measured_loss": [round(lk.downlink_loss, 3) for lk in r.links],
        "setpoints_per_s": float(r.setpoints_sent.sum()) / len(r.links) / max(r.now_s, 1e-9),
        "failsafes": sum(1 for k, _, _ in f.events if k == "failsafe_recovering"),
        "vehicle_failsafes": sum(
            1 for ap in f.sim.vehicles for _, what in ap.events if what in ("offboard_loss", "guid_timeout")
        ),
        "garbage": garbage["garbage"],
        "implausible": sum(lk.implausible for lk in r.links),
        "bad_frames": sum(lk.codec.bad_frames for lk in r.links),
        "sim_s": f.now_s,
        "events": [(k, round(t, 2), e) for k, t, e in f.events if k not in ("setpoint", "command", "param")],
    }
    if r.trajectory is not None and r.trajectory.length:
        m = flight_metrics(r.trajectory, f.world, r.reached_goal, r.formation_time_s, 0.0)
        out.update({k: m[k] for k in ("formation_error_p50_m", "formation_error_p90_m", "setpoint_rate_hz")})
        out["collisions"] = m["collisions"]["total"]
        out["mission_time_s"] = m["mission_time_s"]
    if window is not None and r.trajectory is not None:
        out["outage"] = window
        start = next(t for k, t, e in f.events if k == "phase" and e["phase"] == "formation")
        out["rejoin_s"], out["rejoin_peak_error_m"] = _rejoin(r.trajectory, start, window[0] - 1, window[1] + window[2])
    out["completed"] = r.outcome is Outcome.COMPLETED
    return out


def killed_flight(
    mission: Mission, personality: str, after_formation_s: float, watch_s: float, world_seed: int = 42
) -> dict[str, Any]:
    """Fly into the formation phase, then kill the ground station (SIGKILL, sans-IO: it is never
    stepped again and sends nothing more) and watch the emulated vehicles for ``watch_s``.

    Per vehicle: the last setpoint it received, when its own failsafe took it (PX4: offboard
    loss after COM_OF_LOSS_T; ArduPilot: GUID_TIMEOUT's brake), its mode, speed and drift."""
    f = InMemoryFlight(mission, seed=world_seed, personality=personality)
    f.run(500, until=lambda fl: fl.runner.phase == "formation")
    f.run(after_formation_s)
    assert f.runner.phase == "formation" and not f.runner.done, f.runner.error
    timeout = f.runner.mission.autopilot.setpoint_timeout_s
    f.kill()
    kill_s = f.now_s
    p_kill = np.array([ap.position_true for ap in f.sim.vehicles])
    speed_kill = [float(np.linalg.norm(ap.velocity_m)) for ap in f.sim.vehicles]
    last = [ap.last_setpoint_s for ap in f.sim.vehicles]
    f.run(watch_s)
    rows = []
    for i, ap in enumerate(f.sim.vehicles):
        fs = [t for t, what in ap.events if what in ("offboard_loss", "guid_timeout") and t >= kill_s - timeout]
        rows.append(
            {
                "vehicle": i + 1,
                "last_setpoint_s": last[i],
                "failsafe_s": fs[0] if fs else None,
                "failsafe_after_last_setpoint_s": (fs[0] - last[i]) if fs else None,
                "failsafe_after_kill_s": (fs[0] - kill_s) if fs else None,
                "mode": ap.mode_name,
                "armed": ap.armed,
                "crashed": ap.crashed,
                "speed_at_kill_mps": speed_kill[i],
                "speed_end_mps": float(np.linalg.norm(ap.velocity_m)),
                "drift_m": float(np.linalg.norm(np.asarray(ap.position_true) - p_kill[i])),
                "altitude_change_m": float(ap.position_true[2] - p_kill[i][2]),
            }
        )
    return {"personality": personality, "kill_s": kill_s, "timeout_s": timeout, "watch_s": watch_s, "vehicles": rows}
