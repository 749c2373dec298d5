"""The pre-flight check (issue 12 part 3): missions that cannot fit are refused, with the numbers."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from swarmgcs.cli.main import main
from swarmgcs.mission import load_mission
from swarmgcs.mission.preflight import preflight
from swarmgcs.sim.bench import run_bench
from swarmgcs.world.obstacles import Obstacles
from swarmgcs.world.tunnel import Tunnel
from swarmgcs.world.world import World
from tests.conftest import TUNNEL_YAML


def _mission_file(tmp_path: Path, **tunnel) -> Path:
    d = yaml.safe_load(TUNNEL_YAML.read_text())
    d["tunnel"].update(tunnel)
    d["obstacles"]["bands"] = []
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def test_the_articles_mission_is_feasible_on_seeds_0_to_20(mission):
    for seed in range(21):
        assert preflight(mission, mission.build_world(seed)) == [], seed


def test_a_bore_narrower_than_one_vehicle_is_refused(tmp_path):
    m = load_mission(_mission_file(tmp_path, base_radius_m=0.6, min_radius_m=0.6))
    reasons = preflight(m, m.build_world(0))
    assert reasons[0] == (
        "the bore is too narrow for one vehicle: radius 0.60 m at 0.0 m from the entrance, "
        "below r_uav + safety margin = 0.70 m"
    )
    assert any("vehicle 5 stages outside the bore" in r for r in reasons)  # 10 m off the axis


def test_an_obstacle_that_blocks_the_section_is_refused(mission):
    tunnel = Tunnel((0.0, 0.0, 20.0), (80.0, 0.0, 20.0), 0.0, 2.0, 0.0, 2.0)
    # Radius 1.5 m, 0.2 m off the axis in a 2 m bore: the widest gap is 2 + 0.2 − 1.5 = 0.7 m < 1.4 m.
    blocking = Obstacles(np.array([[40.0, 0.2, 20.0]]), np.array([1.5]))
    reasons = preflight(mission, World(tunnel, blocking, 0.5))
    hit = [r for r in reasons if r.startswith("obstacle 1")]
    assert len(hit) == 1 and "leaves no gap of 2 (r_uav + safety margin) = 1.40 m" in hit[0] and "blocked" in hit[0]
    assert "the widest is 0.7" in hit[0]  # the grid's figure, within its 0.14 m half-diagonal of 0.70 m
    passable = Obstacles(np.array([[40.0, 1.0, 20.0]]), np.array([0.5]))  # 2.5 m gap on the far side
    assert not [r for r in preflight(mission, World(tunnel, passable, 0.5)) if r.startswith("obstacle")]


def test_staging_points_too_close_are_refused(mission, world):
    vehicles = tuple(replace(v, staging_m=(1.51, -8.49, 21.0)) if v.id == 1 else v for v in mission.vehicles)
    reasons = preflight(replace(mission, vehicles=vehicles), world)
    assert reasons == ["vehicles 1 and 3 stage 1.00 m apart, closer than formation.min_separation_m = 2.40 m"]


def test_sim_and_bench_refuse_before_flight(tmp_path, capsys):
    path = _mission_file(tmp_path, base_radius_m=0.6, min_radius_m=0.6)
    assert main(["sim", str(path), "--seed", "3"]) == 4
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "swarmgcs: mission tunnel, seed 3: refused before flight"
    assert err[1].startswith("swarmgcs: preflight: the bore is too narrow for one vehicle: radius 0.60 m")
    assert all(line.startswith("swarmgcs: preflight: ") for line in err[1:])
    summary, runs = run_bench(load_mission(path), range(0, 2), jobs=1)
    assert (summary["runs"], summary["runs_flown"], summary["runs_refused"]) == (2, 0, 2)
    assert summary["runs_reached_goal"] == 0 and runs[0]["refused"][0].startswith("the bore is too narrow")
