"""The simulator: determinism, the goal, event vs periodic transmission, honest metrics, CLI contract."""

import json
import subprocess
import sys

import numpy as np
import pytest

from swarmgcs.record.trajectory import Trajectory
from swarmgcs.sim.bench import aggregate, run_bench
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.sim.simulator import simulate
from swarmgcs.world.obstacles import Obstacles
from swarmgcs.world.world import World

from .conftest import ENV, TUNNEL_YAML, simulated
from .mission_text import short, write_variant

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs(mission):
    return {
        "event": simulated(mission, 42, "event"),  # shared with the other tests of this flight
        "event_again": simulate(mission, 42, "event"),  # a run of its own: the determinism check
        "periodic": simulated(mission, 42, "periodic"),
    }


def _strip(m):
    return {k: v for k, v in m.items() if k != "wall_time_s"}


def test_same_seed_same_numbers_to_the_bit(runs):
    a, b = runs["event"], runs["event_again"]
    assert _strip(a.metrics) == _strip(b.metrics)
    assert np.array_equal(a.trajectory.p, b.trajectory.p)
    assert np.array_equal(a.trajectory.held, b.trajectory.held)


def test_reaches_the_goal_from_staging(runs, mission):
    r = runs["event"]
    assert r.metrics["reached_goal"]
    tr = r.trajectory
    staging = np.array([v.staging_m for v in mission.vehicles])
    assert np.array_equal(tr.p[0], staging)  # starts airborne at the staging positions
    li = mission.leader_index
    assert np.linalg.norm(tr.p[-1, li] - np.array(mission.tunnel.end_m)) < 1.0
    err = np.linalg.norm(tr.p_d[-1] - tr.p[-1], axis=1)
    assert (err < 1.0).all()
    # the goal was held for 2 s: the last 100 ticks all within tolerance
    hold = int(mission.control.goal_hold_s * mission.control.rate_hz)
    tail = np.linalg.norm(tr.p_d[-hold:] - tr.p[-hold:], axis=-1)
    assert (tail < 1.0).all()
    # the followers were NOT in formation at the start, and formed up before the traverse
    assert np.linalg.norm(tr.p_d[0] - tr.p[0], axis=1).max() > 5.0
    assert r.formup_time_s is not None and r.formup_time_s < mission.formation.formup_timeout_s


def test_event_policy_saves_setpoints_at_a_small_cost_in_accuracy(runs):
    """The default mission (avoidance on), issue 2's criterion: at most 10 setpoints a second per
    vehicle (periodic sends 50) with the follower p50 within 10 % of periodic's. Seed 42 measured
    1.081x at 7.26 Hz with the command lead and 25 Hz perception (docs/decisions.md, "Command lead")."""
    ev, per = runs["event"].metrics, runs["periodic"].metrics
    assert per["setpoint_rate_hz"] == pytest.approx(50.0)
    assert ev["setpoint_rate_hz"] <= 10.0
    assert ev["formation_error_p50_m"] <= 1.1 * per["formation_error_p50_m"]


PLANTS = ("ideal", "px4_sih", "ardupilot")


def _core_metrics(job: tuple) -> dict:
    """(In a worker process) the metrics of seed 42 without avoidance or the safety filter for
    ``(policy, plant)``."""
    from dataclasses import replace

    from swarmgcs.mission import load_mission

    m = load_mission(TUNNEL_YAML)
    core = replace(m, avoidance=replace(m.avoidance, enabled=False), safety=replace(m.safety, enabled=False))
    return simulate(core, 42, job[0], plant=job[1]).metrics


@pytest.fixture(scope="module")
def core_metrics():
    """The six bare-core flights, two at a time in a pool of two processes (as the bench runs them)."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(policy, plant) for plant in PLANTS for policy in ("event", "periodic")]
    with ProcessPoolExecutor(max_workers=2) as pool:
        return dict(zip(jobs, pool.map(_core_metrics, jobs), strict=True))


@pytest.mark.parametrize("plant", PLANTS)
def test_event_policy_costs_nothing_on_the_bare_core(core_metrics, plant):
    # Without avoidance the commands are smooth: the keep-alive dominates the rate and the event
    # policy tracks as well as sending every tick, on every plant. On PX4 SIH the observer's
    # estimate moves between sends: measured 42 vs 39 mm (seed 42; observer at 1 rad/s, which
    # lags the drag while the leader accelerates), hence the 5 mm slack.
    ev, per = core_metrics[("event", plant)], core_metrics[("periodic", plant)]
    assert ev["setpoint_rate_hz"] <= 5.0
    assert per["formation_error_p50_m"] < 0.05
    assert ev["formation_error_p50_m"] <= max(1.1 * per["formation_error_p50_m"], per["formation_error_p50_m"] + 0.005)


def test_vehicle_holds_setpoints_between_transmissions(runs):
    tr = runs["event"].trajectory
    held, sent = tr.held, tr.sent
    changed = np.any(held[1:] != held[:-1], axis=-1)
    assert not np.any(changed & ~sent[1:])  # the held setpoint changes only when one is sent
    assert sent.mean() < 0.2  # and most ticks send nothing


def test_keepalive_bounds_gaps_between_setpoints(runs, mission):
    tr = runs["event"].trajectory
    for i in range(len(tr.ids)):
        times = tr.t[tr.sent[:, i]]
        assert np.diff(times).max() <= mission.transmission.keepalive_s + 1e-9


def test_metrics_agree_with_the_trajectory(runs, mission, world):
    r = runs["event"]
    m, tr = r.metrics, r.trajectory
    assert m["setpoints_sent"] == int(tr.sent.sum())
    assert m["triggers"] == int(tr.fired.sum())
    assert m["setpoint_rate_hz"] == pytest.approx(tr.sent.sum() / 5 / m["mission_time_s"])
    d = r.world.obstacles.centre_distances(tr.p)
    assert m["min_obstacle_clearance_m"] == pytest.approx(d.min() - 1.0 - 0.5)
    c = m["collisions"]
    assert c["total"] == c["obstacle"] + c["wall"] + c["uav"]
    # without avoidance the formation flies into obstacles; they must be counted
    touching = (d < 1.5).any(axis=-1)
    assert (c["obstacle"] > 0) == bool(touching.any())


def _straight_line_trajectory(points):
    tr = Trajectory((1, 2), 0, len(points))
    for k, p in enumerate(points):
        z = np.zeros((2, 3))
        tr.record(k * 0.02, p, z, p, z, z, np.zeros(2), np.zeros(2, bool), np.zeros(2, bool))
    return tr


def test_collision_events_counted_once_per_contact(world):
    w = World(world.tunnel, Obstacles(np.array([[50.0, 20.0, 20.0]]), np.array([1.0])), 0.5)
    xs = np.linspace(45, 55, 501)
    pts = []
    for x in xs:  # vehicle 1 flies straight through the obstacle; vehicle 2 passes 3 m away
        pts.append(np.array([[x, 20.0, 20.0], [x, 20.0, 23.0]]))
    for x in xs[::-1]:  # and back again: a second contact
        pts.append(np.array([[x, 20.0, 20.0], [x, 20.0, 23.0]]))
    m = flight_metrics(_straight_line_trajectory(pts), w, False, 20.0, 0.0)
    assert m["collisions"] == {"obstacle": 2, "wall": 0, "uav": 0, "total": 2}
    assert m["min_obstacle_clearance_m"] == pytest.approx(-1.5)
    assert m["min_uav_separation_m"] == pytest.approx(3.0)


def test_wall_and_uav_collisions_counted(world):
    w = World(world.tunnel, Obstacles(np.zeros((0, 3)), np.zeros(0)), 0.5)
    pts = [np.array([[50.0, 20.0, 20.0 + z], [50.0, 20.0, 20.0 + z - 0.6]]) for z in np.linspace(0, 14.8, 200)]
    m = flight_metrics(_straight_line_trajectory(pts), w, False, 4.0, 0.0)
    assert m["collisions"]["wall"] == 1  # vehicle 1 reaches d_wall = 0.2 ≤ r_uav
    assert m["collisions"]["uav"] == 1  # 0.6 m apart < 2 r_uav the whole time: one event
    assert m["min_wall_clearance_m"] == pytest.approx(15.0 - 14.8 - 0.5)


SIM_KEYS = {
    "reached_goal",
    "mission_time_s",
    "collisions",
    "min_obstacle_clearance_m",
    "min_wall_clearance_m",
    "min_uav_separation_m",
    "formation_error_mean_m",
    "formation_error_p50_m",
    "formation_error_p90_m",
    "lyapunov_exponent",
    "convergence_time_s",
    "triggers",
    "setpoints_sent",
    "setpoint_rate_hz",
    "wall_time_s",
}


def test_cli_sim_json_is_exactly_one_object(tmp_path):
    # The tunnel's first 40 m: the CLI's output is the point, not the whole traverse.
    mission = write_variant(tmp_path, "short.yaml", short)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmgcs",
            "sim",
            str(mission),
            "--seed",
            "42",
            "--json",
            "--out",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=ENV,
    )
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)  # the whole of stdout is one JSON document
    assert SIM_KEYS <= obj.keys()
    assert set(obj["collisions"]) == {"obstacle", "wall", "uav", "total"}
    assert obj["reached_goal"] is True
    out = tmp_path / "run"
    for name in (
        "metrics.json",
        "trajectory.npz",
        "trajectory.csv",
        "flight_3d.png",
        "formation_error.png",
        "lyapunov.png",
    ):
        assert (out / name).stat().st_size > 0
    npz = np.load(out / "trajectory.npz")
    assert npz["p"].shape[1:] == (5, 3)
    assert (out / "flight_3d.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "uav3_p_x" in header


def test_bench_aggregates_over_seeds(mission):
    """Two seeds in a pool of two (seeds 3, 4, 5 before: the aggregation and the pool are the same
    with two), seed 42 among them so the in-process run to compare with is the session's shared
    one rather than a fourth simulation."""
    summary, runs = run_bench(mission, range(41, 43), jobs=2)
    assert summary["runs"] == 2 and [r["seed"] for r in runs] == [41, 42]
    assert summary["seeds"] == [41, 43]
    assert summary["runs_reached_goal"] == sum(r["reached_goal"] for r in runs)
    assert summary["runs_with_collision"] == sum(r["collisions"]["total"] > 0 for r in runs)
    p50 = [r["formation_error_p50_m"] for r in runs]
    assert summary["formation_error_p50_m"]["median"] == pytest.approx(np.median(p50))
    assert summary["formation_error_p50_m"]["max"] == pytest.approx(max(p50))
    assert summary["collisions"]["total"]["min"] == min(r["collisions"]["total"] for r in runs)
    assert "seed" not in summary and "reached_goal" not in summary
    # a run in the pool gives the same numbers as one in this process
    alone = simulated(mission, 42).metrics
    assert _strip(alone) == {k: v for k, v in _strip(runs[1]).items() if k != "seed"}


def test_aggregate_skips_undefined_values():
    runs = [
        {"reached_goal": True, "collisions": {"total": 0}, "convergence_time_s": None, "x": 1.0},
        {"reached_goal": False, "collisions": {"total": 2}, "convergence_time_s": 4.0, "x": 3.0},
    ]
    s = aggregate(runs)
    assert s["runs_reached_goal"] == 1 and s["runs_with_collision"] == 1
    assert s["convergence_time_s"] == {"median": 4.0, "p90": 4.0, "min": 4.0, "max": 4.0, "defined": 1}
