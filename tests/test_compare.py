"""The comparison (issue 13 part 2): `compare` flies both methods over the same seeds and writes
the article's table and figures; a local-minimum event is an entry into the local-minimum state."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swarmgcs.cli.main import main
from swarmgcs.core.apf import ApfParams, apf_forces
from swarmgcs.core.apf_astar import apf_trapped
from swarmgcs.core.avoidance import AvoidanceParams
from swarmgcs.sim.avoidance_record import AvoidanceRecord
from swarmgcs.sim.compare import ARTICLE, LABELS, METHODS, ROWS, local_minimum_rate, lyapunov_band, table_figures
from swarmgcs.sim.metrics import LYAPUNOV_INITIAL_S, lyapunov_exponent, lyapunov_series

from .mission_text import _replace, short, write_variant

FIGURES = ("lyapunov.png", "formation_error_cdf.png", "collision_risk.png", "local_minimum_rate.png")


def test_compare_writes_both_methods_table_json_and_figures(tmp_path, capsys):
    """Two seeds of the tunnel's first 40 m, 6 s of each flight: enough to fill every figure."""
    path = write_variant(
        tmp_path, "short.yaml", short, lambda t: _replace(t, "time_limit_s: 240.0", "time_limit_s: 6.0")
    )
    out = tmp_path / "cmp"
    assert main(["compare", str(path), "--seeds", "0:2", "--jobs", "1", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "compare: AETIPC 2/2 runs" in captured.err and "compare: APF-A* 2/2 runs" in captured.err
    data = json.loads((out / "compare.json").read_text())
    assert data["seeds"] == [0, 2] and set(data["methods"]) == set(METHODS)
    for method in METHODS:
        entry = data["methods"][method]
        assert [r["seed"] for r in entry["runs"]] == [0, 1]
        assert entry["table"]["runs_flown"] == 2 and entry["table"]["mission_time_median_s"] == pytest.approx(
            6.0, abs=0.05
        )
        assert entry["lyapunov_band"]["runs"][0] == 2 and len(entry["lyapunov_band"]["median"]) >= 5
    # The baseline sends every tick, AETIPC on events.
    assert data["methods"]["apf_astar"]["table"]["setpoint_rate_median_hz"] == pytest.approx(50.0)
    assert data["methods"]["aetipc"]["table"]["setpoint_rate_median_hz"] < 25.0
    runs = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted((r["method"], r["seed"]) for r in runs) == [(m, s) for m in METHODS for s in (0, 1)]
    assert all("local_minimum_events" in r and r["lyapunov_v_1hz"] for r in runs)
    md = (out / "compare.md").read_text()
    for text in (md, captured.out):
        header = text[text.index("| metric") :].splitlines()[0]
        assert all(LABELS[m] in header for m in METHODS) and header.count("article") == 2
        for _key, label, _fmt in ROWS:
            assert f"| {label} |" in text
    row = next(line for line in md.splitlines() if line.startswith("| E_form, 90th"))
    assert row.rstrip(" |").endswith(f"{ARTICLE['e_form_p90_m'][0]:.2f} | {ARTICLE['e_form_p90_m'][1]:.2f}")
    for name in FIGURES:
        assert (out / name).stat().st_size > 10_000, name


def test_a_local_minimum_entry_is_a_flag_going_from_clear_to_set(world):
    rec = AvoidanceRecord(world, 2, 10, frame_ticks=5)
    far = np.full(2, 1e3)  # no close pass
    frames = [[True, False], [True, False], [False, False], [True, True], [True, True], [False, True], [True, False]]
    for trapped in frames:
        rec.record_frame(np.zeros((2, 3)), far, np.array(trapped))
    m = rec.metrics(0.02, weights=False)
    # vehicle 0 enters on frames 0, 3 and 6; vehicle 1 once, on frame 3
    assert m["local_minimum_entries"] == 4
    assert m["local_minimum_events"] == 4  # a dwell of one frame: every entry off target is one
    assert m["local_minimum_time_s"] == pytest.approx(8 * 5 * 0.02)  # vehicle-frames set × 5 ticks
    assert "avoidance_weight_mean" not in m and m["near_miss_cells"] == []
    assert local_minimum_rate({"local_minimum_events": 4, "mission_time_s": 120.0}) == pytest.approx(2.0)
    assert local_minimum_rate({"local_minimum_entries": 6, "mission_time_s": 60.0}, "local_minimum_entries") == 6.0


def test_a_local_minimum_event_is_a_stay_of_a_second_off_target_in_the_bore(world):
    """The table's events (issue 13): a stay in the state of ``dwell`` frames or more, counted
    once, while the vehicle is in the bore and off its target; a shorter stay, or one on the
    target or outside the bore, is an entry only."""
    from swarmgcs.sim.avoidance_record import dwell_frames

    assert dwell_frames(0.02, 2) == 25  # 1 s of 25 Hz frames
    rec = AvoidanceRecord(world, 3, 10, frame_ticks=1, dwell_frames=3)
    far = np.full(3, 1e3)
    # vehicle 0: a stay of 5 frames, off target: one event, on its 3rd frame
    # vehicle 1: stays of 2 frames, off target: entries, no event
    # vehicle 2: a stay of 5 frames, but on target (or outside the bore) until its 5th frame
    frames = [
        ([True, True, True], [True, True, False]),
        ([True, True, True], [True, True, False]),
        ([True, False, True], [True, True, False]),
        ([True, True, True], [True, True, False]),
        ([True, True, True], [True, True, True]),
        ([False, False, False], [True, True, True]),
    ]
    events = []
    for trapped, off in frames:
        rec.record_frame(np.zeros((3, 3)), far, np.array(trapped), np.array(off))
        events.append(rec.trapped_events)
    m = rec.metrics(0.02, weights=False)
    assert events == [0, 0, 1, 1, 2, 2]  # vehicle 0 on frame 3, vehicle 2 once it is off, frame 5
    assert m["local_minimum_events"] == 2
    assert m["local_minimum_entries"] == 4  # 0 once, 1 twice, 2 once


def test_the_baselines_local_minimum_flag_is_its_repulsion_against_the_motion():
    """One vehicle 3 m before an obstacle (radius 0.5 m, on the axis): moving at it, the
    repulsion opposes the motion (λ = 1 > λ_th); moving away or across it, not."""
    p = np.array([[10.0, 0.0, 20.0]])
    forces = apf_forces(p, [50.0, 0.0, 20.0], [[13.0, 0.0, 20.0]], [0.5], p, [0.0], [10.0], 0, ApfParams())
    ind = AvoidanceParams()
    for v, expect in (([1.0, 0.0, 0.0], True), ([-1.0, 0.0, 0.0], False), ([0.0, 1.0, 0.0], False)):
        assert apf_trapped(forces, np.array([v]), ind).tolist() == [expect]


def test_the_initial_exponent_fits_only_the_first_20_s():
    """λ's row (issue 13) is the decay of V over §3.3.1 Fig. 6's "initial stage (0–20 s)": a V
    that decays at 0.5 /s for 20 s and then climbs back gives λ = −0.5 there, while a line through
    the whole 60 s flight is nearly flat."""
    t = np.arange(0.0, 60.0, 0.02)
    v = np.where(t <= 20.0, np.exp(-0.5 * t), np.exp(-10.0 + 0.25 * (t - 20.0)))
    assert lyapunov_exponent(t, v, LYAPUNOV_INITIAL_S) == pytest.approx(-0.5)
    assert abs(lyapunov_exponent(t, v)) < 0.1
    assert table_figures([_run(v=-0.5, flight=0.05), _run(v=-0.3, flight=-0.01), _run(v=-0.4, flight=0.0)])[
        "lyapunov_exponent_median"
    ] == pytest.approx(-0.4)


def _run(v: float, flight: float) -> dict:
    return {
        "collisions": {"total": 0},
        "reached_goal": True,
        "lyapunov_exponent_initial": v,
        "lyapunov_exponent": flight,
    }


def test_the_v_series_is_sampled_once_a_second_and_banded_over_the_runs_still_flying():
    t = np.arange(0.0, 3.01, 0.02)
    assert lyapunov_series(t, 100.0 * np.exp(-t)) == pytest.approx([100.0, 36.79, 13.53, 4.979])
    band = lyapunov_band([{"lyapunov_v_1hz": [4.0, 2.0, 1.0]}, {"lyapunov_v_1hz": [2.0, 1.0]}])
    assert band["runs"] == [2, 2, 1] and band["median"] == [3.0, 1.5, 1.0] and band["t_s"] == [0.0, 1.0, 2.0]
