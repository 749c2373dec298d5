"""Whole flights of the ground station against the emulator, in memory (sans-IO both sides).

The long flights run two at a time: each such test's flight and its assertions are a function
(``_full_mission``, ``_interrupt``, ...) that a pool of two worker processes runs, all of this
module's selected ones submitted when the first is needed (:func:`flown`); the test waits for
its own and re-raises what failed there (the worker's traceback is shown). Same flights, same
assertions; on an idle 2-core machine about half the wall time.
"""

import functools
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sitl_bridge.personalities.base import DENIED
from swarmgcs.flight.outcome import Outcome
from swarmgcs.mission import load_mission
from swarmgcs.sim.metrics import flight_metrics

from ..conftest import TUNNEL_YAML, simulated
from ..mission_text import short, write_variant
from .harness import InMemoryFlight

pytestmark = pytest.mark.slow


def _clear(mission):
    """The tunnel without obstacles: until avoidance lands, a formation that flies straight
    through an obstacle crashes in the emulator (as it should)."""
    return replace(mission, obstacles=replace(mission.obstacles, bands=()))


@functools.cache
def _missions():
    """(the tunnel mission, the clear one), loaded once in each process."""
    m = load_mission(TUNNEL_YAML)
    return m, _clear(m)


@functools.cache
def _short_mission():
    """The tunnel's first 40 m with its first five obstacles, the finish and landing kept."""
    with tempfile.TemporaryDirectory() as folder:
        return load_mission(write_variant(Path(folder), "short.yaml", short))


def _full_mission_of(personality: str):
    """What the full-mission flight flies: PX4 the article's whole tunnel, ArduPilot its first
    40 m, take-off to landing (the whole traverse over MAVLink on ArduPilot cost the suite 60 s of
    CPU; the PX4 lock-step pair, tools/ and `fly` fly it whole)."""
    return _missions()[0] if personality == "px4" else _short_mission()


@pytest.fixture(scope="module")
def clear_mission(mission):
    return _clear(mission)


#: test name -> the pooled flights it needs, given its parameters.
_JOBS = {
    "test_latency_is_compensated_by_predicting_what_the_vehicles_hold": lambda p: [("_latency", ())],
    "test_full_mission_through_the_obstacles_lands_every_vehicle": lambda p: [("_full_mission", (p["personality"],))],
    "test_interrupt_mid_flight_brings_every_vehicle_to_a_safe_stop_then_landing": lambda p: [
        ("_interrupt", ("px4", "AUTO.LAND")),
        ("_interrupt", ("ardupilot", "LAND")),
    ],
    "test_keepalive_holds_offboard_while_the_formation_sits_still": lambda p: [
        ("_keepalive", (p["personality"], p["stall_budget_s"], p["gap_s"]))
    ],
    "test_a_vehicle_failure_from_the_missions_emulator_section_brings_the_swarm_down": lambda p: [("_failure", ())],
    "test_telemetry_stop_is_flagged_within_half_a_second_then_the_swarm_stops": lambda p: [("_telemetry_stop", ())],
    "test_commands_are_capped_at_the_tilt_each_vehicle_reports": lambda p: [
        ("_tilt_cap", (p["personality"], p["param"], p["value"], p["tilt_deg"]))
    ],
}


#: the pooled flights, longest first (for packing two at a time)
_ORDER = ("_latency", "_full_mission", "_interrupt", "_keepalive", "_failure", "_telemetry_stop", "_tilt_cap")


def _run_job(name: str, args: tuple):
    """In a worker process: one pooled flight, its assertions included."""
    return globals()[name](*args)


@pytest.fixture(scope="module")
def flown(request):
    """``flown(name, *args)``: the result of the pooled flight ``name(*args)``, raising what it raised."""
    wanted: list[tuple[str, tuple]] = []
    for item in request.session.items:
        jobs = _JOBS.get(getattr(item, "originalname", item.name))
        if item.module is request.module and jobs is not None:
            callspec = getattr(item, "callspec", None)
            wanted += [j for j in jobs(callspec.params if callspec else {}) if j not in wanted]
    wanted.sort(key=lambda j: _ORDER.index(j[0]))
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = {j: pool.submit(_run_job, *j) for j in wanted}

        def get(name: str, *args):
            key = (name, args)
            if key not in futures:
                futures[key] = pool.submit(_run_job, *key)
            return futures[key].result(timeout=900)

        yield get


def _modes(flight):
    return [ap.mode_name for ap in flight.sim.vehicles]


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_full_mission_through_the_obstacles_lands_every_vehicle(mission, personality, flown):
    """The article's tunnel with its 15 obstacles (seed 42), avoidance on: the emulator crashes a
    vehicle that touches anything, so reaching the goal means none did."""
    m = flown("_full_mission", personality)
    # the simulator on the same plant (issue 11: within 15 %)
    flown_mission = _full_mission_of(personality)
    sim = simulated(flown_mission, 42, plant=flown_mission.plant_name(personality)).metrics
    assert abs(m["formation_error_p50_m"] - sim["formation_error_p50_m"]) <= 0.15 * sim["formation_error_p50_m"]


def _full_mission(personality):
    mission = _full_mission_of(personality)
    f = InMemoryFlight(mission, seed=42, personality=personality)
    f.run(400)
    r = f.runner
    assert r.done and r.outcome is Outcome.COMPLETED, r.error
    assert r.reached_goal
    assert f.phases() == ["connect", "preflight", "configure", "launch", "staging", "formation", "finish"]
    # every vehicle went through the tunnel, left it and landed, disarmed, at its landing point
    from swarmgcs.flight.runner import landing_points

    land = landing_points(mission, f.world.tunnel)
    p = np.array([ap.position_true for ap in f.sim.vehicles])
    for i, ap in enumerate(f.sim.vehicles):
        assert ap.landed and not ap.armed
        assert np.linalg.norm(p[i, :2] - land[i, :2]) < 1.5 and p[i, 2] == pytest.approx(0.0, abs=0.05)
    assert "goal" in f.kinds() and "landed" in f.kinds()
    # the loss-of-setpoint behaviour was set and read back
    params = {(e["vehicle"], e["name"]): e["value"] for k, _, e in f.events if k == "param"}
    if personality == "px4":
        assert params[(1, "COM_OF_LOSS_T")] == 1.0 and params[(1, "COM_OBL_RC_ACT")] == 5
    else:
        assert params[(1, "GUID_TIMEOUT")] == 1.0 and params[(1, "GUID_OPTIONS")] == 48
    # metrics from telemetry, the sim's definitions
    assert not any(ap.crashed for ap in f.sim.vehicles)
    m = flight_metrics(r.trajectory, f.world, r.reached_goal, r.formation_time_s, 0.0)
    assert m["collisions"]["total"] == 0 and m["min_obstacle_clearance_m"] >= 0.2
    assert m["setpoint_rate_hz"] <= 10.0
    return m


def test_every_landing_point_is_past_the_exit_when_the_homes_reach_far_back(clear_mission):
    """A home pattern reaching farther behind the leader than its staging distance is still
    carried wholly past the exit (family ``mixed`` seed 10033 landed a vehicle onto the bore's
    floor): each landing point is outside the section, its rearmost point as far past the exit
    as the leader stages before the entrance, and the pattern is kept (its differences)."""
    from dataclasses import replace as with_

    from swarmgcs.flight.runner import landing_points

    m = clear_mission
    li = m.leader_index
    far = [
        with_(v, home_m=(v.home_m[0] - 60.0, v.home_m[1], v.home_m[2])) if i == (li + 1) % len(m.vehicles) else v
        for i, v in enumerate(m.vehicles)
    ]
    m = with_(m, vehicles=tuple(far))
    tunnel = m.build_world(42).tunnel
    land = landing_points(m, tunnel)
    assert not tunnel.closest(land).in_section.any()
    back = float(np.linalg.norm(np.asarray(m.vehicles[li].staging_m) - tunnel.centreline(0.0)))
    past = (land - tunnel.centreline(1.0)) @ tunnel.tangent(1.0)
    assert past.min() == pytest.approx(back)
    homes = np.array([v.home_m for v in m.vehicles])
    np.testing.assert_allclose(
        np.linalg.norm(land[:, None, :2] - land[None, :, :2], axis=-1),
        np.linalg.norm(homes[:, None, :2] - homes[None, :, :2], axis=-1),
        atol=1e-9,
    )


def test_silent_url_fails_with_one_line_naming_it(clear_mission):
    f = InMemoryFlight(clear_mission)
    f.downlink_alive[2] = False
    f.run(60)
    r = f.runner
    assert r.outcome is Outcome.CONNECT_FAILED
    assert r.error == "no heartbeat within 15 s from: mem:px4:3"
    assert f.now_s == pytest.approx(15.0, abs=0.05)


def test_refused_arm_aborts_cleanly_with_the_autopilots_reason(clear_mission):
    f = InMemoryFlight(clear_mission)
    f.sim.vehicles[1].personality.arm_check = lambda now: (DENIED, "Arming denied: battery too low")
    f.run(60)
    r = f.runner
    assert r.outcome is Outcome.FAILED
    assert "mem:px4:2: ARM refused: MAV_RESULT_DENIED (Arming denied: battery too low)" in r.error
    assert "takeoff" not in " ".join(e.get("command", "") for _, _, e in f.events).lower()
    # the vehicles that did arm were disarmed again on the ground
    assert not any(ap.armed for ap in f.sim.vehicles)
    assert all(ap.landed for ap in f.sim.vehicles)


def test_telemetry_stop_is_flagged_within_half_a_second_then_the_swarm_stops(flown):
    flown("_telemetry_stop")


def _telemetry_stop():
    _, clear_mission = _missions()
    f = InMemoryFlight(clear_mission)
    f.run(400, until=lambda fl: fl.runner.phase == "formation" and fl.now_s > 25.0)
    cut = f.now_s
    status = f.runner.status()
    assert status.phase == "formation" and all(v.link_ok and not v.flags for v in status.vehicles)
    assert 0.0 < status.leader_progress < 1.0 and status.vehicles[2].role == "leader"
    f.downlink_alive[3] = False
    f.run(0.6)
    status = f.runner.status()  # what the pilot sees: vehicle 4 stale, the others fine
    assert status.vehicles[3].flags == ("STALE",) and status.vehicles[3].telemetry_age_s > 0.5
    assert not any(v.flags for i, v in enumerate(status.vehicles) if i != 3)
    f.run(10)
    stale = [t for k, t, e in f.events if k == "telemetry_stale" and e["vehicle"] == 4]
    assert stale and stale[0] - cut <= 0.5 + 0.03  # within 0.5 s (+ the tick that notices)
    assert f.runner.outcome is Outcome.FAILED and "telemetry lost" in f.runner.error
    # everyone was commanded to hold, then to land, each acknowledged (vehicle 4 too: its uplink works)
    assert all(m in ("AUTO.LAND",) for m in _modes(f)), _modes(f)


def test_interrupt_mid_flight_brings_every_vehicle_to_a_safe_stop_then_landing(flown):
    for personality, landing in (("px4", "AUTO.LAND"), ("ardupilot", "LAND")):
        flown("_interrupt", personality, landing)


def _interrupt(personality, landing):
    _, clear_mission = _missions()
    f = InMemoryFlight(clear_mission, personality=personality)
    f.run(400, until=lambda fl: fl.runner.phase == "formation" and fl.now_s > 30.0)
    f.runner.interrupt()
    f.run(5)
    assert f.runner.done and f.runner.outcome is Outcome.INTERRUPTED
    cmds = [e["command"] for k, _, e in f.events if k == "command" and e["vehicle"] == 1]
    stop = "DO_SET_MODE HOLD" if personality == "px4" else "DO_SET_MODE BRAKE"
    assert cmds[-2:] == [stop, "DO_SET_MODE LAND"]
    assert all(m == landing for m in _modes(f)), _modes(f)


@pytest.mark.parametrize(
    "personality,stall_budget_s,gap_s", [("px4", 0.0, 0.4), ("ardupilot", 0.0, 0.4), ("px4", 0.75, 0.25)]
)
def test_keepalive_holds_offboard_while_the_formation_sits_still(personality, stall_budget_s, gap_s, flown):
    """The last case is speedup 10: a 75 ms wall stall is 0.75 s of mission time, so the
    keep-alive shortens to 0.25 s to keep inside the 1 s setpoint timeout.

    The formation sits still for 15 s (30 s before): 15 times the 1 s setpoint timeout, and at
    least 37 keep-alives per vehicle at 0.4 s (the assertion asks for over 30, as before)."""
    flown("_keepalive", personality, stall_budget_s, gap_s)


def _keepalive(personality, stall_budget_s, gap_s):
    _, clear_mission = _missions()
    still = replace(
        clear_mission, formation=replace(clear_mission.formation, formup_tolerance_m=1e-6, formup_timeout_s=40.0)
    )
    f = InMemoryFlight(still, personality=personality)
    f.runner.stall_budget_s = stall_budget_s
    f.run(400, until=lambda fl: fl.runner.phase == "formation")
    start = f.now_s
    f.run(15.0)
    assert f.runner.phase == "formation" and f.runner.outcome is None  # no failsafe in 15 s
    offboard = "OFFBOARD" if personality == "px4" else "GUIDED"
    assert all(m == offboard for m in _modes(f))
    sends = [(e["vehicle"], t) for k, t, e in f.events if k == "setpoint" and t >= start]
    for vid in range(1, 6):
        times = np.array([t for v, t in sends if v == vid])
        assert len(times) > 30 and np.diff(times).max() <= gap_s + 0.011  # the keep-alive


def test_a_port_shared_by_two_vehicles_is_refused_before_anything_is_commanded(clear_mission):
    """PX4 SITL's ports collide past 10 instances (instance 10 sends to the GCS port 14550):
    a udpin socket hearing several autopilots would answer the wrong one."""
    f = InMemoryFlight(clear_mission)
    deliver = f._deliver

    def leaky(out):  # vehicle 2's traffic also reaches vehicle 1's link
        deliver(out)
        for i, link, data in out:
            if i == 1 and link == 0:
                f.runner.receive(0, data, f.sim.now_s, datagram=True)

    f._deliver = leaky
    f.run(30)
    assert f.runner.outcome is Outcome.FAILED
    assert "several vehicles answer on one link" in f.runner.error and "mem:px4:1 (systems 1, 2)" in f.runner.error
    assert not any(k == "command" for k in f.kinds())


def test_latency_is_compensated_by_predicting_what_the_vehicles_hold(flown):
    """0.3 s each way (at speedup 10, 30 ms of wall-clock scheduling delay): the states are carried
    forward under the setpoints each vehicle holds meanwhile, so the formation flies as with none.

    The flight without latency, which only gives the reference metrics, stops when the formation
    has reached the goal (its metrics are those of the whole flight, measured identical: the
    landing adds none); the flight with latency is flown to the end, landing included."""
    flown("_latency")


def _latency():
    _, clear_mission = _missions()
    base = InMemoryFlight(clear_mission)
    base.run(300, until=lambda fl: fl.runner.phase == "finish")
    assert base.runner.reached_goal
    late = InMemoryFlight(clear_mission, latency_s=0.3)
    late.run(300)
    assert late.runner.outcome is Outcome.COMPLETED, late.runner.error
    assert late.runner.links[0].telemetry.rtt_s == pytest.approx(0.6, abs=0.02)  # TIMESYNC measured it
    m0 = flight_metrics(base.runner.trajectory, base.world, True, base.runner.formation_time_s, 0.0)
    m1 = flight_metrics(late.runner.trajectory, late.world, True, late.runner.formation_time_s, 0.0)
    # On the PX4 SIH plant (issue 11) the prediction also carries the observer's drag estimate, itself
    # 0.3 s old: measured p90 0.090 vs 0.052 m (point mass: within 1.25x); 0.47 m without the estimate.
    assert m1["formation_error_p90_m"] <= 2.0 * m0["formation_error_p90_m"]
    assert m1["collisions"]["total"] == 0


def test_a_vehicle_failure_from_the_missions_emulator_section_brings_the_swarm_down(flown):
    flown("_failure")


def _failure():
    from swarmgcs.mission.schema import EmulatorConfig, EmulatorFaultsConfig, FailureConfig

    _, clear_mission = _missions()
    failing = replace(
        clear_mission,
        emulator=EmulatorConfig(EmulatorFaultsConfig(failures=(FailureConfig(vehicle=5, at_s=45.0, kind="motor"),))),
    )
    f = InMemoryFlight(failing)
    f.run(120)
    assert f.runner.outcome is Outcome.FAILED
    assert "mem:px4:5: disarmed in flight (Failure injected: motor, disarming)" in f.runner.error
    abort = next(t for k, t, _ in f.events if k == "abort")
    assert abort == pytest.approx(45.0, abs=1.1)  # the disarm shows in the next 1 Hz heartbeat
    assert f.sim.vehicles[4].crashed
    assert [ap.mode_name for i, ap in enumerate(f.sim.vehicles) if i != 4] == ["AUTO.LAND"] * 4


@pytest.mark.parametrize(
    "personality,param,value,tilt_deg",
    [("ardupilot", "ANGLE_MAX", 2000.0, 20.0), ("px4", "MPC_TILTMAX_AIR", 35.0, 35.0)],
)
def test_commands_are_capped_at_the_tilt_each_vehicle_reports(personality, param, value, tilt_deg, flown):
    """Issue 11: the ground station reads each vehicle's maximum tilt before flight and caps its
    commands at 0.9·g·tan(tilt) (ArduPilot's jerk-limited plant rang into limit cycles on 10 m/s²
    commands); the emulator's vehicles report what the mission's bridge parameters set."""
    flown("_tilt_cap", personality, param, value, tilt_deg)


def _tilt_cap(personality, param, value, tilt_deg):
    import math

    _, clear_mission = _missions()
    f = InMemoryFlight(clear_mission, personality=personality, bridge_params=((param, value),))
    f.run(120.0, until=lambda fl: "staging" in fl.phases())
    assert "staging" in f.phases(), f.runner.error
    assert f.runner.tilt_deg == pytest.approx(tilt_deg)
    cap = 0.9 * 9.80665 * math.tan(math.radians(tilt_deg))
    assert f.runner.mission.limits.a_max_mps2 == pytest.approx(cap)
    f.run(20.0)
    sent = [e["accel_m"] for k, _, e in f.events if k == "setpoint"]
    assert sent and all(math.hypot(*a) <= cap + 1e-3 for a in sent)  # the events round to 0.1 mm/s²
