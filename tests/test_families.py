"""Scenario families (issue 12, part 1): every family loads, draws valid missions within its
ranges, stages them inside the extended bore, writes them as files that load back equal, and
``bench`` runs families with a per-family breakdown."""

from __future__ import annotations

import json
import re
from itertools import combinations
from pathlib import Path

import numpy as np
import pytest

from swarmgcs.cli.main import main
from swarmgcs.errors import MissionError
from swarmgcs.mission import load_mission
from swarmgcs.mission.families import (
    Scenario,
    formation_slots,
    generate,
    is_family_file,
    load_family,
    scenario,
)
from swarmgcs.mission.family_schema import END_MARGIN_M, Family, spec_bounds
from swarmgcs.mission.writer import write_mission
from swarmgcs.world.tunnel import Tunnel

from .conftest import ROOT, TUNNEL_YAML

FAMILIES = ROOT / "missions" / "families"
QUICK = FAMILIES / "smoke" / "quick.yaml"  # the short family for tests, outside the folder's bench
FILES = sorted(FAMILIES.glob("*.yaml")) + [QUICK]
SEEDS = range(20)
_CACHE: dict[tuple[str, int], Scenario] = {}


def _scenario(path: Path, seed: int) -> Scenario:
    key = (path.name, seed)
    if key not in _CACHE:
        _CACHE[key] = scenario(load_family(path), seed)
    return _CACHE[key]


def test_there_are_at_least_ten_families_and_each_is_a_family_file():
    assert len(FILES) >= 11
    assert all(is_family_file(f) for f in FILES)
    assert not is_family_file(TUNNEL_YAML)
    names = {load_family(f).family for f in FILES}
    assert names >= {"article", "narrow", "wide", "long", "dense", "none", "grids", "lines", "columns", "vees"}
    assert {f.stem for f in FILES} == names  # the file is named for its family


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_every_value_in_a_family_file_says_where_it_comes_from(path):
    for n, line in enumerate(path.read_text().splitlines(), 1):
        body = line.split("#")[0]
        if re.match(r"^\s*[a-z_0-9]+:\s*\S", body) and not body.lstrip().startswith("family:"):
            assert "Source:" in line or "Reason:" in line, f"{path.name}:{n} has no source or reason: {line}"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_generate_is_deterministic_in_the_seed_and_differs_between_seeds(path):
    family = load_family(path)
    assert generate(family, 3) == generate(family, 3)
    assert generate(family, 3).seed == 3
    drawn = {json.dumps(_scenario(path, s).params | {"seed": 0}, sort_keys=True) for s in SEEDS}
    assert len(drawn) > len(SEEDS) // 2  # fixed-geometry families still vary their formation or obstacles
    worlds = [_scenario(path, s).mission.build_world() for s in (0, 1)]
    assert _scenario(path, 0).mission != _scenario(path, 1).mission
    if len(worlds[0].obstacles) and len(worlds[1].obstacles):
        assert not np.array_equal(worlds[0].obstacles.centres_m, worlds[1].obstacles.centres_m)


def _within(value: float, spec, tol: float = 1e-9) -> bool:
    lo, hi = spec_bounds(spec)
    return lo - tol <= value <= hi + tol


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_generated_missions_are_valid_and_within_the_familys_ranges(path):
    f: Family = load_family(path)
    for seed in SEEDS:
        sc = _scenario(path, seed)
        m, p = sc.mission, sc.params
        t = m.tunnel
        assert m.seed == seed and m.name == f"{f.family}-{seed}"
        chord = float(np.linalg.norm(np.subtract(t.end_m, t.start_m)))
        assert _within(chord, f.tunnel.length_m, 2e-3)
        assert _within(t.base_radius_m, f.tunnel.base_radius_m) and _within(
            t.radius_variation, f.tunnel.radius_variation
        )
        assert _within(t.min_radius_m / t.base_radius_m, f.tunnel.min_radius_fraction, 1e-3)
        assert 0.0 <= t.bend_m <= spec_bounds(f.tunnel.bend_m)[1]
        assert t.start_m[2] == t.end_m[2] == t.base_radius_m  # the bore's floor on the ground
        # obstacles: the count within range (less what could not be placed), inside the margins
        world = m.build_world()  # as load_mission checks: the layout places
        n_obs = len(world.obstacles)
        assert n_obs == p["obstacles"] == sum(b.count for b in m.obstacles.bands)
        lo, hi = spec_bounds(f.obstacles.count)
        assert lo - p["obstacles_dropped"] <= n_obs <= hi
        inner = (END_MARGIN_M - 1e-6, world.tunnel.length_m - END_MARGIN_M + 1e-6)
        assert all(inner[0] <= b.from_m <= b.to_m <= inner[1] for b in m.obstacles.bands)
        assert _within(m.obstacles.radius_m, f.obstacles.radius_m)
        assert _within(m.obstacles.min_spacing_m - 2 * m.obstacles.radius_m, f.obstacles.min_gap_m, 2e-3)
        # the formation: shape, count, spacing, the leader in the centre slot
        assert p["shape"] in f.formation.shape
        n = len(m.vehicles)
        if p["shape"] == "grid":
            rows, cols = (int(x) for x in p["grid"].split("x"))
            assert rows in range(
                int(spec_bounds(f.formation.grid_rows)[0]), int(spec_bounds(f.formation.grid_rows)[1]) + 1
            )
            assert cols in range(
                int(spec_bounds(f.formation.grid_cols)[0]), int(spec_bounds(f.formation.grid_cols)[1]) + 1
            )
            assert n == rows * cols
        else:
            assert _within(n, f.formation.vehicles)
        assert 3 <= n <= 25  # the range
        assert _within(m.formation.spacing_m, f.formation.spacing_m, 2e-3)
        assert m.formation.ref_radius_m == t.base_radius_m
        assert m.leader_vehicle.slot == (0.0, 0.0, 0.0)
        assert len({v.slot for v in m.vehicles}) == n
        assert m.control.time_limit_s > (world.tunnel.length_m + 12.0) / m.leader.cruise_speed_mps
        # the issue's ranges (quick is the tests' short family, shorter on purpose)
        if f.family != "quick":
            assert 8.0 <= t.base_radius_m <= 30.0 and 80.0 - 1e-3 <= chord <= 300.0 + 1e-3 and n_obs <= 40


def test_the_shipped_families_fit_their_bores_but_mixed():
    """Every family but ``mixed`` (the stress family) keeps its formation >= wall_clearance_m from
    the wall over its sampled seeds; ``mixed`` draws some that do not fit, and says so."""
    for path in FILES:
        fits = [_scenario(path, s).params["fits"] for s in SEEDS]
        if path.stem == "mixed":
            assert not all(fits) and any(fits)
        else:
            assert all(fits), path.stem


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_staging_points_lie_inside_the_extended_bore_apart_with_homes_on_the_ground_below(path):
    for seed in SEEDS:
        m = _scenario(path, seed).mission
        t = m.tunnel
        tunnel = Tunnel(t.start_m, t.end_m, t.bend_m, t.base_radius_m, t.radius_variation, t.min_radius_m)
        c0 = tunnel.centreline(0.0)
        tan = tunnel.tangent(0.0)
        staging = np.array([v.staging_m for v in m.vehicles])
        rel = staging - c0
        along = rel @ tan
        radial = np.linalg.norm(rel - along[:, None] * tan, axis=1)
        assert (along < 0.0).all()  # before the entrance plane: outside the tunnel
        assert (t.base_radius_m - radial >= 1.5).all()  # >= 1.5 m inside the extended wall
        gaps = [np.linalg.norm(a - b) for a, b in combinations(staging, 2)]
        assert min(gaps) >= 3.0 - 1e-9
        homes = np.array([v.home_m for v in m.vehicles])
        np.testing.assert_array_equal(homes[:, :2], staging[:, :2])
        assert (homes[:, 2] == 0.0).all()
        li = m.leader_index  # the leader on the axis, in the first row
        np.testing.assert_allclose(radial[li], 0.0, atol=0.02)
        assert along[li] == pytest.approx(along.max(), abs=0.02)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_a_generated_mission_written_to_yaml_loads_back_equal(path, tmp_path):
    for seed in (0, 7):
        m = _scenario(path, seed).mission
        out = write_mission(m, tmp_path / f"{m.name}.yaml", "header line\nsecond")
        assert out.read_text().startswith("# header line\n# second\n")
        assert load_mission(out) == m


def test_the_family_command_writes_the_mission_generate_draws(tmp_path, capsys):
    out = tmp_path / "m.yaml"
    path = FAMILIES / "narrow.yaml"
    assert main(["family", str(path), "--seed", "5", "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert load_mission(out) == generate(load_family(path), 5)
    assert main(["family", str(path), "--seed", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == _scenario(path, 5).params


def test_formation_slots_have_their_shapes():
    def as_set(a):
        return {tuple(float(x) for x in r) for r in a}

    assert as_set(formation_slots("cross", 5)) == {(0, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)}
    assert as_set(formation_slots("line", 4)) == {(0, 0, 0), (0, 1, 0), (0, -1, 0), (0, 2, 0)}
    assert as_set(formation_slots("column", 3)) == {(0, 0, 0), (-1, 0, 0), (-2, 0, 0)}
    assert as_set(formation_slots("vee", 5)) == {(0, 0, 0), (-1, 1, 0), (-1, -1, 0), (-2, 2, 0), (-2, -2, 0)}
    grid = formation_slots("grid", 0, 5, 5)
    assert len(as_set(grid)) == 25 and grid[:, 0].max() == 0 and np.abs(grid[:, 1:]).max() == 2
    assert tuple(formation_slots("grid", 0, 4, 3)[0]) == (0, 0, 0)
    for shape in ("cross", "line", "column", "vee", "grid"):
        assert tuple(formation_slots(shape, 7)[0]) == (0, 0, 0)  # the leader first, at the origin


def _family_file(tmp_path: Path, body: str, name: str = "f.yaml") -> Path:
    path = tmp_path / name
    path.write_text(f"family: {path.stem}\nbase: {TUNNEL_YAML}\n{body}")
    return path


def test_a_layout_the_bore_cannot_hold_is_reduced_deterministically_and_recorded(tmp_path):
    path = _family_file(
        tmp_path,
        "tunnel: {length_m: 40.0, base_radius_m: 8.0, bend_m: 0.0}\n"
        "obstacles: {count: 40, radius_m: 1.5, min_gap_m: 4.0, bands: 2}\n"
        "formation: {shape: [line], vehicles: 3, spacing_m: 3.0}\n",
    )
    f = load_family(path)
    a, b = scenario(f, 0), scenario(f, 0)
    assert a == b
    assert 0 < a.params["obstacles"] < 40 and a.params["obstacles"] + a.params["obstacles_dropped"] == 40
    assert len(a.mission.build_world().obstacles) == a.params["obstacles"]


@pytest.mark.parametrize(
    ("body", "where"),
    [
        ("tunnel:\n  base_radius_m: [12.0, 8.0]\n", r"f\.yaml:4: tunnel\.base_radius_m: a range is \[lo, hi\]"),
        ("formation:\n  shapes: [cross]\n", r"f\.yaml:4: formation\.shapes: unknown key \(did you mean 'shape'\?\)"),
        ("formation:\n  shape: [cross, hexagon]\n", r"f\.yaml:4: formation\.shape\[1\]: must be one of"),
        ("obstacles:\n  count: {one_of: []}\n", r"f\.yaml:4: obstacles\.count\.one_of: give at least one choice"),
        ("tunnel:\n  bend_m: [1.0, 2.0, 3.0]\n", r"f\.yaml:4: tunnel\.bend_m: must have 2 items, got 3"),
        ("tunnel:\n  length_m: [15.0, 30.0]\n", r"f\.yaml:4: tunnel\.length_m: obstacles keep 10 m from each end"),
        ("tunnel:\n  radius_variation: 1.5\n", r"f\.yaml:4: tunnel\.radius_variation: must be < 1\.0, got 1\.5"),
    ],
)
def test_a_bad_family_file_fails_in_one_line_naming_file_key_and_line(tmp_path, body, where):
    path = _family_file(tmp_path, body)
    with pytest.raises(MissionError, match=where) as info:
        load_family(path)
    assert "\n" not in str(info.value)


def test_a_bad_family_fails_the_cli_with_exit_status_2(tmp_path, capsys):
    path = _family_file(tmp_path, "tunnel:\n  length_m: -5.0\n")
    assert main(["bench", str(path), "--seeds", "0:1", "--jobs", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.fullmatch(r"swarmgcs: \S*f\.yaml:4: tunnel\.length_m: must be > 0\.0, got -5\.0", err), err


def test_sim_given_a_family_file_points_to_the_family_command(capsys):
    path = QUICK
    line = next(n for n, text in enumerate(path.read_text().splitlines(), 1) if text.startswith("family:"))
    assert main(["sim", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"swarmgcs: {path}:{line}: family: a scenario family, not a mission: "
        f"write one with `swarmgcs family {path} --seed S --out m.yaml`"
    )


def test_bench_runs_a_folder_of_families_with_a_per_family_breakdown(tmp_path, capsys):
    """Two copies of the quick family (a short bore, three vehicles), one seed each, in-process."""
    quick = QUICK.read_text().replace("base: ../../tunnel.yaml", f"base: {TUNNEL_YAML}")
    for name in ("qa", "qb"):
        (tmp_path / f"{name}.yaml").write_text(quick.replace("family: quick", f"family: {name}"))
    (tmp_path / "notes.yaml").write_text("just: a file\n")  # not a family: skipped
    out = tmp_path / "out"
    assert main(["bench", str(tmp_path), "--seeds", "0:1", "--jobs", "1", "--json", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 2 and set(summary["families"]) == {"qa", "qb"}
    for name, fs in summary["families"].items():
        assert fs["runs"] == 1
        assert (
            fs["params"]["base_radius_m"]["median"] == _scenario(tmp_path / f"{name}.yaml", 0).params["base_radius_m"]
        )
        assert sum(v["runs"] for v in fs["by_shape"].values()) == 1
    runs = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert [r["family"] for r in runs] == ["qa", "qb"]
    for r in runs:
        assert {"base_radius_m", "length_m", "obstacles", "shape", "vehicles"} <= set(r["params"])
        assert r["params"]["vehicles"] == 3 and isinstance(r["reached_goal"], bool)
    # the same seed of the same family is the same mission: the two copies fly the same flight
    assert runs[0]["formation_error_p50_m"] == runs[1]["formation_error_p50_m"]
