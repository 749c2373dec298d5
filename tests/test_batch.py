"""The batched simulator (issue 13 part 4): each seed of a batch is the single-run sim's, to the bit."""

from dataclasses import replace

import numpy as np
import pytest

from swarmgcs.mission import load_mission
from swarmgcs.sim.batch import simulate_batch
from swarmgcs.sim.bench import run_bench
from swarmgcs.sim.simulator import simulate

from .conftest import TUNNEL_YAML


def _strip(m):
    return {k: v for k, v in m.items() if k != "wall_time_s"}


@pytest.fixture(scope="module")
def cut_short():
    """The tunnel mission's first 6 s (form-up, the trigger firing, the first avoidance): cheap."""
    m = load_mission(TUNNEL_YAML)
    return replace(m, control=replace(m.control, time_limit_s=6.0))


def test_batched_seeds_are_the_single_run_sims_to_the_bit(cut_short):
    seeds = [3, 517, 998]  # sampled from the training seeds; their obstacles differ
    batch = simulate_batch(cut_short, seeds)
    assert len(batch) == len(seeds)
    for seed, b in zip(seeds, batch, strict=True):
        a = simulate(cut_short, seed)
        assert _strip(a.metrics) == _strip(b.metrics)
        for name in ("p", "v", "p_d", "held", "threshold", "fired", "sent"):
            assert np.array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name)), (seed, name)
    assert all(b.metrics["triggers"] > 0 for b in batch)  # the impulse law ran, batched
    # the seeds' worlds differ, so the batch really flew different flights
    assert not np.array_equal(batch[0].trajectory.p, batch[1].trajectory.p)


def test_bench_batch_gives_the_runs_of_the_single_run_bench(cut_short):
    m = replace(cut_short, control=replace(cut_short.control, time_limit_s=1.0))
    seeds = range(40, 43)
    _, single = run_bench(m, seeds, jobs=1)
    _, batched = run_bench(m, seeds, jobs=1, batch=2)  # a batch of two, then one of one
    assert [r["seed"] for r in batched] == list(seeds)
    assert [_strip(r) for r in batched] == [_strip(r) for r in single]
    assert all(r["wall_time_s"] > 0.0 for r in batched)  # the batch's time, shared


def test_a_seed_that_finishes_early_leaves_the_others_to_the_bit(cut_short, monkeypatch):
    """The article's seeds all meet the goal on one tick; here some are made to finish at 0.6 s
    (the goal test forced for worlds whose first obstacle lies nearer the entrance), in the
    single-run sim and in the batch alike, and the rest fly on unchanged."""
    import swarmgcs.core.swarm as swarm

    m = replace(cut_short, control=replace(cut_short.control, time_limit_s=1.5))
    seeds = [11, 12, 13, 14]
    first_x = {s: float(m.build_world(s).obstacles.centres_m[0, 0]) for s in seeds}
    cut_x = float(np.median(list(first_x.values())))
    real = swarm.formation_progress

    def forced(plan, state, error_m, p_leader, t_s, elapsed_s):
        go, formup, since, reached, ref = real(plan, state, error_m, p_leader, t_s, elapsed_s)
        early = t_s >= 0.6 and float(plan.world.obstacles.centres_m[0, 0]) < cut_x
        return go, formup, since, reached or early, ref

    real_batch = swarm.formation_progress_batch

    def forced_batch(plans, progress, error_m, p_leader, t_s, elapsed_s):  # the batch's goal test, forced alike
        out, reached = real_batch(plans, progress, error_m, p_leader, t_s, elapsed_s)
        early = np.array([t_s >= 0.6 and float(pl.world.obstacles.centres_m[0, 0]) < cut_x for pl in plans])
        return out, reached | early

    monkeypatch.setattr(swarm, "formation_progress", forced)
    monkeypatch.setattr(swarm, "formation_progress_batch", forced_batch)
    batch = simulate_batch(m, seeds)
    times = [b.metrics["mission_time_s"] for b in batch]
    assert min(times) < max(times)  # some left the batch early, some flew on
    for seed, b in zip(seeds, batch, strict=True):
        a = simulate(m, seed)
        assert _strip(a.metrics) == _strip(b.metrics)
        assert np.array_equal(a.trajectory.p, b.trajectory.p)


def test_other_plant_and_policy_batched_to_the_bit(cut_short):
    """ArduPilot's plant (jerk limit, second-order axes) and the periodic policy, batched."""
    m = replace(cut_short, control=replace(cut_short.control, time_limit_s=3.0))
    seeds = [21, 22]
    batch = simulate_batch(m, seeds, policy="periodic", plant="ardupilot")
    for seed, b in zip(seeds, batch, strict=True):
        a = simulate(m, seed, policy="periodic", plant="ardupilot")
        assert _strip(a.metrics) == _strip(b.metrics)
        assert np.array_equal(a.trajectory.held, b.trajectory.held)
    assert batch[0].metrics["setpoint_rate_hz"] == pytest.approx(m.control.rate_hz)  # periodic: every tick


def test_the_article_mission_flies_the_whole_tick_batched(cut_short):
    """Every seed of the tunnel mission has the same vehicles, obstacle count and tunnel: the
    batch is uniform (targets, avoidance, filter, goal test over (B, N, ·)), not the per-seed
    fallback the tests above would pass on too."""
    from swarmgcs.sim.batch import uniform
    from swarmgcs.sim.simulator import start_flight

    assert uniform([start_flight(cut_short, s)[0] for s in (3, 517, 998)])


def test_the_filter_acting_in_a_batch_is_the_single_runs(cut_short):
    """ArduPilot's plant through the first obstacles: training seeds 1 and 9 have the safety
    filter project their commands (its per-seed path inside the batched test)."""
    m = replace(cut_short, control=replace(cut_short.control, time_limit_s=36.0))
    seeds = [1, 9]
    batch = simulate_batch(m, seeds, plant="ardupilot")
    for seed, b in zip(seeds, batch, strict=True):
        a = simulate(m, seed, plant="ardupilot")
        assert _strip(a.metrics) == _strip(b.metrics)
        for name in ("p", "held", "sent"):
            assert np.array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name)), (seed, name)
    assert all(b.metrics["safety"]["acted_ticks"] > 0 for b in batch)


def test_the_baseline_batched_is_its_single_run_to_the_bit(cut_short):
    """The APF-A* baseline (issue 13) over (B, N, ·): its replanning at 0 s and 5 s, the forces
    with each seed's obstacles and the local-minimum record are each seed's single run."""
    from swarmgcs.sim.batch import uniform
    from swarmgcs.sim.simulator import start_flight

    m = replace(cut_short, control=replace(cut_short.control, method="apf_astar", time_limit_s=12.0))
    seeds = [4, 600, 10001]
    assert uniform([start_flight(m, s)[0] for s in seeds])
    batch = simulate_batch(m, seeds)
    for seed, b in zip(seeds, batch, strict=True):
        a = simulate(m, seed)
        assert _strip(a.metrics) == _strip(b.metrics)
        for name in ("p", "v", "p_d", "held", "sent"):
            assert np.array_equal(getattr(a.trajectory, name), getattr(b.trajectory, name)), (seed, name)
    assert all(b.metrics["setpoint_rate_hz"] == pytest.approx(m.control.rate_hz) for b in batch)
    assert not np.array_equal(batch[0].trajectory.p, batch[1].trajectory.p)
