"""Formations that fit, flown (issue 12 parts 3–4): the article's mission as before, and a 3 × 3 grid
through a bore that narrows to 4.5 m and widens again."""

from pathlib import Path

import numpy as np
import yaml

from swarmgcs.mission import load_mission
from swarmgcs.mission.preflight import preflight
from swarmgcs.sim.simulator import simulate
from tests.conftest import TUNNEL_YAML, simulated


def test_the_articles_mission_still_reaches_the_goal_without_contact(mission):
    m = simulated(mission, 42).metrics
    assert m["reached_goal"] and m["collisions"]["total"] == 0


def _narrow_grid(tmp_path: Path):
    """The article's mission with nine vehicles in a 3 × 3 grid at 4 m (leader UAV 5 in the
    centre), staged in a 3 m grid 12 m before the entrance, through a bore of 10 m at the portals
    and 4.5 m in the middle (R_b 10, α_r 0.55), without obstacles: the shape alone is tested."""
    d = yaml.safe_load(TUNNEL_YAML.read_text())
    d["name"] = "narrow_grid"
    d["tunnel"].update(base_radius_m=10.0, radius_variation=0.55, min_radius_m=4.5)
    d["obstacles"]["bands"] = []
    d["formation"].update(spacing_m=4.0, ref_radius_m=10.0, leader_id=5)
    entry = np.array([10.0, 0.0, 20.0])
    ahead, left, up = np.array([1.0, 1.0, 0.0]) / np.sqrt(2), np.array([-1.0, 1.0, 0.0]) / np.sqrt(2), np.eye(3)[2]
    cells = [(a, b) for b in (1, 0, -1) for a in (1, 0, -1)]
    d["vehicles"] = []
    for k, (a, b) in enumerate(cells):
        st = entry - 12.0 * ahead + 3.0 * (a * left + b * up)
        d["vehicles"].append(
            {"id": k + 1, "slot": [0.0, a, b], "home_m": [*st[:2].tolist(), 0.0], "staging_m": st.tolist()}
        )
    path = tmp_path / "narrow_grid.yaml"
    path.write_text(yaml.safe_dump(d))
    return load_mission(path)


def test_a_grid_reshapes_through_a_narrowing_and_reaches_the_goal(tmp_path):
    """Contacts are not asserted: vehicle–vehicle and wall safety is the lead's safety filter."""
    mission = _narrow_grid(tmp_path)
    assert preflight(mission, mission.build_world(42)) == []
    result = simulate(mission, 42)
    assert result.metrics["reached_goal"]
    tr, world = result.trajectory, result.world
    li = mission.leader_index
    followers = [i for i in range(9) if i != li]
    # The shape flown: each follower's target relative to the leader (p_d = p_leader + offset).
    off = tr.p_d[:, followers] - tr.p[:, li : li + 1]
    t_lead = world.tunnel.closest(tr.p[:, li]).t
    tangent = world.tunnel.tangent(t_lead)
    axial = np.einsum("tni,ti->tn", off, tangent)
    # Each target's distance from the bore's axis at its own station (the leader on its axis):
    # slots behind the leader follow its path round the bend (formation.along_path).
    on_axis = world.tunnel.centreline(t_lead)[:, None, :] + off
    lateral = world.tunnel.closest(on_axis).d_tunnel
    s_lead = world.tunnel.arc_length(t_lead)
    narrow = np.abs(s_lead - world.tunnel.length_m / 2) < 2.0
    assert narrow.any()
    assert axial[narrow].min() < -8.0  # spread along the axis: the tail over 8 m back
    free = 4.5 - 0.5 - 0.2 - mission.formation.fit_clearance_m
    # Within the free radius across (to 10 cm: a slot's left/up are in the path's frame at its own
    # station, and the closest axis point of a curved bore is a little off that station; the
    # leader, 0.06–0.12 m off the axis at the neck, moves that station: 2.125 m with the article's
    # wall field, 2.178 m with the wall felt from the slots, issue 12 session 8, of 2.1 m).
    assert lateral[narrow].max() <= free + 0.1
    # Every pair of targets (the leader at its own position) at least min_separation_m apart.
    pts = np.concatenate([np.zeros((len(off), 1, 3)), off], axis=1)
    gaps = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1)[:, *np.triu_indices(9, 1)]
    # (to 2 %: layers spaced along the path are a chord apart on the inside of the bend)
    assert gaps.min() >= mission.formation.min_separation_m * 0.98
    # Recovered at the exit: one layer again (the forward offsets those of the standard grid, 0).
    assert np.abs(axial[-1]).max() < 0.3
