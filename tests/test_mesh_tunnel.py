"""Tunnels from meshes (issue 15, part 4): extraction, its error bound, refusals, flights in sim."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from swarmgcs.errors import MissionError
from swarmgcs.sim.metrics import flight_metrics
from swarmgcs.sim.simulator import simulate
from swarmgcs.world.mesh_shapes import bent_pipe, drift
from swarmgcs.world.mesh_tunnel import MeshTunnelError, extract_profile, surface_distance
from swarmgcs.world.tunnel import ring_mesh

from .mesh_missions import load, write_mission


@pytest.fixture(scope="module")
def meshes():
    # coarser than the defaults (7,680 triangles each): a third of the extraction and check time
    return {"pipe": bent_pipe(ring_step_m=0.5, ring_points=32), "drift": drift(ring_step_m=0.5, ring_points=32)}


@pytest.fixture(scope="module")
def profiles(meshes):
    return {k: extract_profile(m, 0.5) for k, m in meshes.items()}


def test_the_bent_pipes_centreline_and_radius_are_recovered(profiles):
    prof = profiles["pipe"]
    # the generating centreline: (10 + 60u, 24u(1 − u), 20), radius 12 m less the bumps
    u = (prof.stations_m[:, 0] - 10.0) / 60.0
    off = np.hypot(prof.stations_m[:, 1] - 24.0 * u * (1.0 - u), prof.stations_m[:, 2] - 20.0)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(prof.stations_m, axis=0), axis=1))])
    near_bumps = (np.abs(s - 20.0) < 4.0) | (np.abs(s - 38.0) < 4.0)
    assert off[~near_bumps].max() < 0.03
    assert off[near_bumps].max() < 0.4  # a bump moves its sections' area centroids away from it
    np.testing.assert_allclose(prof.stations_m[[0, -1]], [[10.0, 0.0, 20.0], [70.0, 0.0, 20.0]], atol=1e-6)
    # away from the bumps the radius is the pipe's, less the 32-gon's sag (12·(1 − cos 5.6°) = 5.8 cm)
    clear = (s > 52.0) & (s < 58.0)
    np.testing.assert_allclose(prof.radii_m[clear], 12.0 - 0.058, atol=0.01)
    assert prof.radii_m.min() < 10.0  # the 2.5 m bump is seen


def test_the_drifts_radius_is_its_inscribed_circle(profiles):
    prof = profiles["drift"]
    # 30 × 20 m: the nearest wall from the centre is the floor or the roof, 10 m away
    np.testing.assert_allclose(prof.radii_m, 10.0, atol=0.01)
    np.testing.assert_allclose(prof.stations_m[:, 2], 20.0, atol=0.01)


@pytest.mark.parametrize("name", ["pipe", "drift"])
def test_the_fitted_wall_is_never_farther_than_the_meshs(name, meshes, profiles):
    """The contact and clearance figures use the fitted profile: it must not put the wall
    farther from a vehicle than it is (checked against the exact distance to the triangles)."""
    prof = profiles[name]
    rng = np.random.default_rng(3)
    t = rng.uniform(0.02, 0.98, 60)
    _, lat, up = prof.frame(t)
    th = rng.uniform(0.0, 2.0 * np.pi, t.size)
    rho = prof.radius(t) * np.sqrt(rng.uniform(0.0, 1.0, t.size))
    p = prof.centreline(t) + rho[:, None] * (np.cos(th)[:, None] * lat + np.sin(th)[:, None] * up)
    err = prof.closest(p).d_wall - surface_distance(meshes[name], p)
    assert err.max() <= 0.01


@pytest.mark.parametrize("name,mesh_file", [("pipe", "pipe.stl"), ("drift", "drift.ply")])
def test_a_mesh_mission_flies_to_the_goal_with_no_contact(name, mesh_file, meshes, tmp_path):
    mission = load(write_mission(tmp_path, meshes[name], mesh_file))
    assert mission.tunnel.mesh == str(tmp_path / "scans" / mesh_file)  # resolved beside the mission
    r = simulate(mission)
    m = r.metrics
    assert m["reached_goal"]
    assert m["collisions"]["total"] == 0
    assert m["min_wall_clearance_m"] > 1.0
    leader = r.trajectory.p[-1, mission.leader_index]
    assert np.linalg.norm(leader - r.world.tunnel.centreline(1.0)) < mission.control.goal_tolerance_m


def test_an_obj_mesh_loads_the_same_profile_as_its_stl(tmp_path):
    stl = load(write_mission(tmp_path, _pipe(), "short.stl")).build_world().tunnel
    obj = load(write_mission(tmp_path, _pipe(), "short.obj")).build_world().tunnel
    t = np.linspace(0.0, 1.0, 7)
    np.testing.assert_allclose(obj.centreline(t), stl.centreline(t), atol=1e-6)
    np.testing.assert_allclose(obj.radius(t), stl.radius(t), atol=1e-6)
    np.testing.assert_allclose(stl.centreline(t)[:, 0], 10.0 + 12.0 * t, atol=1e-6)  # the straight pipe's axis


@pytest.mark.slow
def test_a_mesh_tunnel_flies_over_mavlink_against_the_emulator(tmp_path):
    """The ground station's runner and the emulator in memory (tests/gcs/harness.py): take-off,
    staging, the traverse of a 20 m bumped pipe, the finish and landing. The emulator builds its
    world from the same mission and crashes a vehicle that touches the mesh's wall."""
    from swarmgcs.flight.outcome import Outcome

    from .gcs.harness import InMemoryFlight

    pipe = bent_pipe(
        start_m=(10.0, 0.0, 14.0), length_m=20.0, bend_m=2.0, bumps=((10.0, 0.5, 2.5),), ring_step_m=0.5, ring_points=32
    )
    mission = load(write_mission(tmp_path, pipe, "short.stl", abreast=True))
    f = InMemoryFlight(mission, personality="px4")
    assert f.sim.world.tunnel.length_m == pytest.approx(f.world.tunnel.length_m)  # one world, both sides
    f.run(400)
    assert f.runner.outcome is Outcome.COMPLETED, f.runner.error
    assert f.runner.reached_goal
    assert f.phases() == ["connect", "preflight", "configure", "launch", "staging", "formation", "finish"]
    assert not any(ap.crashed for ap in f.sim.vehicles) and all(ap.landed for ap in f.sim.vehicles)
    m = flight_metrics(f.runner.trajectory, f.world, True, f.runner.formation_time_s, 0.0)
    assert m["collisions"]["total"] == 0 and m["min_wall_clearance_m"] > 1.0


# --- refusals -------------------------------------------------------------------------------------
def _pipe(length_m=12.0, radius_m=4.0, squeeze=None):
    """A short straight pipe along x (rings every 0.5 m, 24 points); ``squeeze(s) → radius``."""
    s = np.arange(0.0, length_m + 1e-9, 0.5)
    r = np.full(s.shape, radius_m) if squeeze is None else squeeze(s)
    th = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    rings = np.stack(
        [np.broadcast_to(s[:, None] + 10.0, (s.size, 24)), r[:, None] * np.cos(th), 20.0 + r[:, None] * np.sin(th)], -1
    )
    return ring_mesh(rings)


def _capped(mesh: trimesh.Trimesh, ends: int) -> trimesh.Trimesh:
    """``mesh`` with its first (``ends`` 1) or both (2) end rings closed by a fan."""
    v, f = np.asarray(mesh.vertices), [np.asarray(mesh.faces)]
    n_ring = 24
    for ring in [0, len(v) // n_ring - 1][:ends]:
        idx = ring * n_ring + np.arange(n_ring)
        centre = len(v)
        v = np.vstack([v, v[idx].mean(axis=0)])
        f.append(np.stack([idx, np.roll(idx, -1), np.full(n_ring, centre)], axis=1))
    return trimesh.Trimesh(v, np.vstack(f), process=False)


def _holed(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(mesh.vertices, np.delete(np.asarray(mesh.faces), [300, 301], axis=0), process=False)


def _plugged(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    plug = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    plug.apply_translation([16.0, 0.0, 20.0])
    v = np.vstack([mesh.vertices, plug.vertices])
    return trimesh.Trimesh(v, np.vstack([mesh.faces, np.asarray(plug.faces) + len(mesh.vertices)]), process=False)


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda: _holed(_pipe()), "not watertight"),
        (lambda: _capped(_pipe(), 1), "one end capped: no through-passage"),
        (lambda: _capped(_pipe(), 2), "both ends capped"),
        (
            lambda: _pipe(squeeze=lambda s: 4.0 - 3.6 * np.exp(-(((s - 6.0) / 1.5) ** 2))),
            "no through-passage for a vehicle of radius 0.5 m: the bore narrows to 0.4",
        ),
        (lambda: _plugged(_pipe()), "a surface inside the bore"),
    ],
    ids=["hole", "one-cap", "two-caps", "blocked", "plug"],
)
def test_a_mesh_that_cannot_be_flown_is_refused_in_one_line(make, message, tmp_path):
    path = write_mission(tmp_path, _pipe(), "good.stl")  # a good mission; then its mesh goes bad
    make().export(tmp_path / "scans" / "good.stl")
    with pytest.raises(MissionError) as exc:
        load(path)
    text = str(exc.value)
    assert "\n" not in text
    assert text.startswith(f"{path}:") and " tunnel.mesh: " in text and str(tmp_path / "scans" / "good.stl") in text
    assert message in text


@pytest.mark.parametrize(
    "content,message",
    [(b"solid x\nfacet garbage\n", "cannot read as a mesh: no triangles in it"), (None, "no such file")],
)
def test_an_unreadable_or_missing_mesh_is_refused_in_one_line(content, message, tmp_path):
    path = write_mission(tmp_path, _pipe(), "scan.stl")
    target = tmp_path / "scans" / "scan.stl"
    if content is None:
        target.unlink()
    else:
        target.write_bytes(content)
    with pytest.raises(MissionError) as exc:
        load(path)
    assert "\n" not in str(exc.value) and " tunnel.mesh: " in str(exc.value) and message in str(exc.value)


def test_extract_refuses_a_closed_surface_directly():
    with pytest.raises(MeshTunnelError, match="both ends capped"):
        extract_profile(trimesh.creation.icosphere(), 0.5)


# --- the profile's queries --------------------------------------------------------------------------
def test_the_profiles_closest_point_matches_a_hand_worked_straight_tube():
    from swarmgcs.world.profile import ProfileTunnel

    prof = ProfileTunnel(np.array([[0.0, 0.0, 5.0], [4.0, 0.0, 5.0], [10.0, 0.0, 5.0]]), np.array([2.0, 3.0, 3.0]))
    c = prof.closest([[2.0, 1.0, 5.0], [-1.0, 0.0, 5.0], [12.0, 0.0, 6.0]])
    np.testing.assert_allclose(c.t, [0.2, 0.0, 1.0])
    np.testing.assert_allclose(c.d_tunnel, [1.0, 1.0, np.hypot(2.0, 1.0)])
    np.testing.assert_allclose(c.radius, [2.5, 2.0, 3.0])  # linear between stations
    np.testing.assert_allclose(c.d_wall, [1.5, 1.0, 3.0 - np.hypot(2.0, 1.0)])
    assert c.in_section.tolist() == [True, False, False]
    assert prof.length_m == 10.0 and prof.heading(0.5) == 0.0


def test_a_warm_start_finds_what_the_full_search_finds(profiles):
    prof = profiles["pipe"]
    rng = np.random.default_rng(5)
    t = rng.uniform(0.0, 1.0, 400)
    p = prof.centreline(t) + rng.normal(0.0, 4.0, (400, 3))
    full = prof.closest(p)
    for k in range(0, 400, 5):  # five vehicles at a time, guesses 0.24 m off (one tick at 12 m/s)
        warm = prof.closest(p[k : k + 5], full.t[k : k + 5] + 0.24 / prof.length_m)
        np.testing.assert_array_equal(warm.t, full.t[k : k + 5])
