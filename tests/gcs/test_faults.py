"""Faults survived (issue 15 part 5), in memory: loss, an outage, a killed ground station, garbage.

The four flights (loss + outage + garbage, and the kill, for each autopilot) run in a pool of two
worker processes, submitted together when the first is needed (as ``test_flight.py`` does). They
fly :func:`~tests.gcs.fault_flights.short_clear` (a 30 m clear tunnel, hold at the goal);
``tools/fault_campaign.py`` flies the article's mission with its obstacles and lands, over many
seeds, and gives the figures in docs/decisions.md.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from swarmgcs.autopilots import strategy_for
from swarmgcs.autopilots.base import LOSS_RISK, survivable_losses
from swarmgcs.mavlink.codec import mavlink
from swarmgcs.mavlink.link import VehicleLink
from swarmgcs.mission import load_mission
from swarmgcs.runtime.recorder import RunRecorder
from swarmgcs.world.frames import GeoOrigin

from ..conftest import TUNNEL_YAML
from .fault_flights import fuzz_link, killed_flight, lossy_flight, short_clear

#: The issue's figures: 30 % loss each way, one vehicle's link down 3 s mid-tunnel.
LOSS = 0.3
OUTAGE = (2, 20.0, 3.0)  # vehicle 2, 20 s into the formation phase (the traverse takes ~40 s), 3 s
#: Seeded fuzz in the test (the campaign feeds 100,000).
FUZZ_DATAGRAMS = 20_000
#: One physics step of the emulator (100 Hz): its failsafe timers fire on the step after.
STEP_S = 0.01


@functools.cache
def _mission():
    return short_clear(load_mission(TUNNEL_YAML))


def _lossy(personality: str) -> dict:
    return lossy_flight(_mission(), personality, LOSS, seed=15, outage=OUTAGE, garbage_per_datagram=1)


def _killed(personality: str) -> dict:
    return killed_flight(_mission(), personality, after_formation_s=12.0, watch_s=8.0)


_JOBS = {
    "test_loss_outage_and_garbage_are_survived": "_lossy",
    "test_a_killed_ground_station_leaves_every_vehicle_in_its_failsafe": "_killed",
}


def _run_job(name: str, personality: str) -> dict:
    return globals()[name](personality)


@pytest.fixture(scope="module")
def flown(request):
    """``flown(name, personality)``: the pooled flight's result."""
    wanted = []
    for item in request.session.items:
        name = _JOBS.get(getattr(item, "originalname", item.name))
        if item.module is request.module and name is not None:
            wanted.append((name, item.callspec.params["personality"]))
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = {j: pool.submit(_run_job, *j) for j in wanted}

        def get(name: str, personality: str) -> dict:
            key = (name, personality)
            if key not in futures:
                futures[key] = pool.submit(_run_job, *key)
            return futures[key].result(timeout=900)

        yield get


# --- the link ------------------------------------------------------------------------------
def _vehicle_packets(seqs: list[int]) -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = b""
    for s in seqs:
        mav.seq = s
        out += bytes(mav.local_position_ned_encode(0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0).pack(mav))
    return out


def test_downlink_loss_is_measured_from_the_vehicles_sequence_numbers():
    link = VehicleLink("t", GeoOrigin(47.0, 8.0, 400.0, 0.0))
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    link.receive(bytes(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)), 0.0, datagram=True)  # seq 0
    # 1..200 with every fourth one lost (wrapping past 255 is the counter's, not a loss)
    kept = [s % 256 for s in range(1, 201) if s % 4]
    for s in kept:
        link.receive(_vehicle_packets([s]), 0.1, datagram=True)
    assert link.downlink_loss == pytest.approx(50 / 200, abs=0.01)
    # a duplicate is neither a loss nor a message more
    before = link.downlink_loss
    link.receive(_vehicle_packets([kept[-1]]), 0.2, datagram=True)
    assert link.downlink_loss == before


def test_commands_of_one_id_wait_for_each_other_so_one_ack_cannot_finish_the_other():
    """A COMMAND_ACK names only the command: with two SET_MESSAGE_INTERVAL in flight on a lossy
    link, one's ACK finished the other, whose stream was then never set (ArduPilot flew blind)."""
    link = VehicleLink("t", GeoOrigin(47.0, 8.0, 400.0, 0.0))
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    link.receive(bytes(mav.heartbeat_encode(2, 3, 0, 0, 3).pack(mav)), 0.0, datagram=True)
    a = link.set_message_interval(32, 50.0, 0.0)
    b = link.set_message_interval(33, 5.0, 0.0)
    sent = [m for m in link.codec.decode(b"".join(link.take_outgoing())) if m.get_type() == "COMMAND_LONG"]
    assert [m.param1 for m in sent] == [32.0]  # b waits
    ack = bytes(mav.command_ack_encode(511, 0, 0, 0, 255, 190).pack(mav))
    link.receive(ack, 0.1, datagram=True)
    link.poll(0.1)
    assert a.state == "done" and b.state == "pending"
    sent = [m for m in link.codec.decode(b"".join(link.take_outgoing())) if m.get_type() == "COMMAND_LONG"]
    assert [m.param1 for m in sent] == [33.0]
    link.receive(ack, 0.2, datagram=True)
    assert b.state == "done"


@pytest.mark.parametrize("personality,clean_s", [("px4", 0.4), ("ardupilot", 0.4)])
def test_keepalive_sends_often_enough_that_a_lossy_link_rarely_misses_a_whole_timeout(personality, clean_s):
    m = load_mission(TUNNEL_YAML)
    s = strategy_for(12 if personality == "px4" else 3, m.autopilot, "t")
    timeout = m.autopilot.setpoint_timeout_s
    assert s.keepalive_for(0.0) == pytest.approx(clean_s)  # as before issue 15: 2.5 sends a timeout
    for loss in (0.1, 0.3, 0.5):
        keep = s.keepalive_for(loss)
        # every send of a whole timeout lost: the vehicle's failsafe; rarer than LOSS_RISK
        assert loss ** math.floor(timeout / keep) < LOSS_RISK
        assert keep >= timeout / (survivable_losses(loss) + 1.5) - 1e-12
    assert s.keepalive_for(0.3) == pytest.approx(timeout / 11.5)  # 10 in a row survived


def test_20000_random_and_mutated_datagrams_into_the_ground_station_link(tmp_path: Path):
    """Noise, mutations of genuine packets and well-formed packets with random fields (NaN,
    infinities, extremes), through the link and the tlog as ``FlightSession.feed`` does: nothing
    raises, no non-finite value reaches the telemetry, the EKF origin stays the vehicle's, and a
    genuine sample afterwards reads right. (The campaign feeds 100,000.)"""
    with RunRecorder(tmp_path / "run", [1]) as rec:
        r = fuzz_link(FUZZ_DATAGRAMS, seed=15, recorder=rec)
    assert r["datagrams"] == FUZZ_DATAGRAMS and r["bad_frames"] > FUZZ_DATAGRAMS // 2
    assert r["decoded"] > FUZZ_DATAGRAMS // 3  # the well-formed third, and mutations that kept a packet
    assert r["implausible"] > 0  # NaN positions, impossible coordinates, a moved origin: dropped
    assert r["telemetry_finite"] and r["origin_kept"]
    assert r["reads_after"] == ([3.0, -4.0, 20.0], [1.0, 0.0, 0.0])  # NED (3, 4, −20) → mission frame


# --- the flights -----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_loss_outage_and_garbage_are_survived(personality, flown):
    """30 % loss on every link both ways, vehicle 2's link down 3 s mid-tunnel and a garbage
    datagram before every real one: the mission completes, nothing touches anything, and the
    vehicle that was cut off (its own failsafe held it) rejoins its slot within 4 s."""
    r = flown("_lossy", personality)
    assert r["completed"] and r["reached_goal"], r["error"]
    assert r["crashed"] == [] and r["collisions"] == 0
    assert 0.25 <= r["dropped"] / (r["dropped"] + r["passed"]) <= 0.35
    assert all(0.15 <= x <= 0.45 for x in r["measured_loss"]), r["measured_loss"]
    assert r["garbage"] > 10_000
    # the cut-off vehicle's own failsafe took it (PX4 hold, ArduPilot brake), then it came back
    assert r["vehicle_failsafes"] >= 1
    assert r["rejoin_s"] is not None and r["rejoin_s"] <= 4.0, r
    assert r["formation_error_p50_m"] <= 0.25


@pytest.mark.slow
@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_a_killed_ground_station_leaves_every_vehicle_in_its_failsafe(personality, flown):
    """SIGKILL, sans-IO: mid-tunnel the runner is never stepped again and sends nothing. Every
    vehicle's own setpoint failsafe takes it one setpoint timeout (COM_OF_LOSS_T / GUID_TIMEOUT,
    1 s, set and read back before flight) after the last setpoint it received, to the step; 8 s
    later it is holding (PX4 AUTO.LOITER) or braked (ArduPilot, GUIDED), armed, in place."""
    r = flown("_killed", personality)
    timeout = r["timeout_s"]
    for v in r["vehicles"]:
        assert v["failsafe_after_last_setpoint_s"] is not None, v
        assert timeout <= v["failsafe_after_last_setpoint_s"] <= timeout + STEP_S + 1e-6, v
        assert v["failsafe_after_kill_s"] <= timeout + STEP_S + 1e-6, v
        assert v["mode"] == ("AUTO.LOITER" if personality == "px4" else "GUIDED"), v
        assert v["armed"] and not v["crashed"] and v["speed_end_mps"] < 0.1, v
        # it stopped where it was: cruise 1.5 m/s for the 1 s timeout, then the stop
        assert v["speed_at_kill_mps"] > 1.0 and v["drift_m"] < 4.0 and abs(v["altitude_change_m"]) < 0.2, v
