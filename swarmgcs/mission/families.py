"""Scenario families (issue 12, part 1): valid missions drawn per family and per seed.

:func:`generate` draws a family's parameters (:mod:`swarmgcs.mission.family_schema`) from its own
generator seeded by the seed, and builds a mission from the family's base mission with the
tunnel, obstacles, vehicles, formation and time limit replaced; the mission's ``seed`` is the
seed, so its obstacles are placed by it too. The same family and seed give the same mission.
docs/decisions.md, "Scenario families (issue 12 part 1)", gives the reasons for each rule.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarmgcs.mission.family_schema import (
    ARTICLE_MISSION,
    END_MARGIN_M,
    Family,
    FloatSpec,
    IntSpec,
    OneOf,
    OneOfInt,
    Shape,
)
from swarmgcs.mission.schema import (
    Mission,
    ObstacleBandConfig,
    ObstaclesConfig,
    TunnelConfig,
    Vec3,
    VehicleConfig,
)
from swarmgcs.world.obstacles import ObstacleBand, ObstacleLayoutError, generate_obstacles
from swarmgcs.world.tunnel import Tunnel

Array = NDArray[np.float64]

#: The generator's stream constant: a family's draws never share a stream with the obstacles'.
_STREAM = 0xFA3117
#: The bend is kept below this fraction of the largest the bore allows (radius of curvature at
#: the apex L²/(8h) = R_b): beyond it the tube folds on itself on the inside of the bend and the
#: closest-point query (one minimum within the bore) no longer holds.
BEND_FRACTION_MAX = 0.75
#: The largest volume fraction a band's obstacles' exclusion spheres take (see _band_capacity).
FILL_MAX = 0.15
#: Leader positions at which the formation's wall clearance is checked (uniform in t).
_FIT_SAMPLES = 41
#: Bisection steps for the largest spacing that fits (1/2¹² of the range).
_FIT_STEPS = 12


@dataclass(frozen=True)
class Scenario:
    """A generated mission and what was drawn for it (JSON-able, for the bench's breakdown)."""

    mission: Mission
    params: dict[str, Any]


def load_family(path: str | Path) -> Family:
    """Load a family file; ``base`` resolved against the file's folder. Raises
    :class:`swarmgcs.errors.MissionError` (one line) on any problem, the base mission's too."""
    from swarmgcs.mission.loader import load_dataclass

    family = load_dataclass(Family, path)
    base = ARTICLE_MISSION if family.base is None else (Path(path).parent / family.base).resolve()
    family = dataclasses.replace(family, base=str(base))
    _base_mission(str(base))  # a bad base fails at load time, naming the base file
    return family


def is_family_file(path: str | Path) -> bool:
    """A YAML file whose top level holds a ``family:`` key (a mission has none)."""
    from swarmgcs.mission.loader import read_yaml

    data, _ = read_yaml(path)
    return isinstance(data, dict) and "family" in data


@functools.lru_cache(maxsize=16)
def _base_mission(path: str) -> Mission:
    from swarmgcs.mission import load_mission

    return load_mission(path)


def generate(family: Family, seed: int) -> Mission:
    """The mission of ``family`` for ``seed`` (>= 0); valid as a loaded mission is."""
    return scenario(family, seed).mission


def scenario(family: Family, seed: int) -> Scenario:
    """The mission of ``family`` for ``seed`` and the parameters drawn for it."""
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    rng = np.random.Generator(np.random.PCG64([seed, _STREAM]))
    base = _base_mission(family.base or str(ARTICLE_MISSION))
    params: dict[str, Any] = {"family": family.family, "seed": seed}
    tunnel_cfg = _draw_tunnel(family, rng, params)
    tunnel = _tunnel(tunnel_cfg)
    slots, leader = _draw_formation(family, rng, params)
    spacing = _draw_spacing(family, rng, tunnel, slots, params)
    obstacles = _draw_obstacles(family, rng, tunnel, base.obstacles, seed, params)
    st = family.staging
    staging = staging_points(tunnel, len(slots), st.distance_m, st.spacing_m, st.wall_clearance_m)
    order = _assign(slots, leader, spacing, staging, tunnel)
    vehicles = tuple(
        VehicleConfig(
            id=i + 1,
            slot=_vec3(slots[i]),
            home_m=_vec3((staging[order[i], 0], staging[order[i], 1], 0.0)),  # on the ground below
            staging_m=_vec3(staging[order[i]]),
        )
        for i in range(len(slots))
    )
    params["staging_back_m"] = round(
        float((staging[0] - staging[-1]) @ tunnel.tangent(0.0)) + family.staging.distance_m, 2
    )
    time_limit = _time_limit(base, tunnel, family.staging.distance_m)
    params["time_limit_s"] = time_limit
    name = f"{family.family}-{seed}"
    mission = dataclasses.replace(
        base,
        name=name,
        seed=seed,
        tunnel=tunnel_cfg,
        obstacles=obstacles,
        vehicles=vehicles,
        formation=dataclasses.replace(
            base.formation, leader_id=leader + 1, spacing_m=spacing, ref_radius_m=tunnel_cfg.base_radius_m
        ),
        control=dataclasses.replace(base.control, time_limit_s=time_limit),
        bus=dataclasses.replace(base.bus, swarm=name),
    )
    mission.build_world()  # what load_mission checks: the layout places (it does, by construction)
    return Scenario(mission, params)


def _vec3(a: Any) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


# --- draws ---------------------------------------------------------------------------------------
def _draw(rng: np.random.Generator, spec: FloatSpec, digits: int = 3) -> float:
    """One value of a float spec, rounded to ``digits`` (mm for lengths: readable mission files)."""
    if isinstance(spec, OneOf):
        return float(spec.one_of[int(rng.integers(len(spec.one_of)))])
    if isinstance(spec, tuple):
        return round(float(rng.uniform(spec[0], spec[1])), digits)
    return float(spec)


def _draw_int(rng: np.random.Generator, spec: IntSpec) -> int:
    if isinstance(spec, OneOfInt):
        return int(spec.one_of[int(rng.integers(len(spec.one_of)))])
    if isinstance(spec, tuple):
        return int(rng.integers(spec[0], spec[1] + 1))
    return int(spec)


def _draw_tunnel(family: Family, rng: np.random.Generator, params: dict[str, Any]) -> TunnelConfig:
    f = family.tunnel
    length = _draw(rng, f.length_m)
    radius = _draw(rng, f.base_radius_m)
    variation = _draw(rng, f.radius_variation)
    floor = round(radius * _draw(rng, f.min_radius_fraction), 3)
    bend_max = round(BEND_FRACTION_MAX * length**2 / (8.0 * radius), 3)
    bend = _draw(rng, f.bend_m)
    params["bend_capped"] = bend > bend_max
    bend = min(bend, bend_max)
    # Reason: the axis at the height of R_b, so the bore's floor is on the ground, as in the
    # article (P_s at z = 20 m = R_b): nothing of the bore, nor a staging point, is underground.
    z = radius
    cfg = TunnelConfig(
        start_m=(10.0, 0.0, z),  # Table 1: P_s at x = 10 m
        end_m=(10.0 + length, 0.0, z),
        bend_m=bend,
        base_radius_m=radius,
        radius_variation=variation,
        min_radius_m=floor,
        mesh_path_points=max(2, round(length)),  # Table 1: 80 rings for 80 m
        mesh_segments=30,  # Table 1: N_seg
    )
    params.update(
        length_m=length,
        base_radius_m=radius,
        radius_variation=variation,
        min_radius_m=floor,
        bend_m=bend,
    )
    return cfg


def _tunnel(cfg: TunnelConfig) -> Tunnel:
    return Tunnel(
        cfg.start_m, cfg.end_m, cfg.bend_m, cfg.base_radius_m, cfg.radius_variation, cfg.min_radius_m,
        cfg.mesh_path_points, cfg.mesh_segments,
    )  # fmt: skip


def _draw_formation(family: Family, rng: np.random.Generator, params: dict[str, Any]) -> tuple[Array, int]:
    """The slots ``(N, 3)`` (spacings: forward, left, up) and the leader's index (0: first)."""
    f = family.formation
    shape: Shape = f.shape[int(rng.integers(len(f.shape)))]
    n = _draw_int(rng, f.vehicles)
    rows, cols = _draw_int(rng, f.grid_rows), _draw_int(rng, f.grid_cols)
    slots = formation_slots(shape, n, rows, cols)
    params.update(
        shape=shape,
        vehicles=len(slots),
        grid=f"{rows}x{cols}" if shape == "grid" else None,
    )
    return slots, 0


def formation_slots(shape: Shape, n: int, rows: int = 3, cols: int = 3) -> Array:
    """Standard slots ``(N, 3)`` in spacings (forward, left, up), the leader first at the origin.

    cross: arms left, right, up, down filled in turn; line: abreast, alternately left and right;
    column: one behind the other (leader in front); vee: apex in front, arms back-left and
    back-right at 45°; grid: ``rows × cols`` in the cross-section (``n`` unused), the leader in
    the centre cell (the one left of and below the centre when a side is even).
    """
    out = [(0.0, 0.0, 0.0)]
    if shape == "grid":
        rc, cc = (rows - 1) // 2, (cols - 1) // 2
        out += [(0.0, float(j - cc), float(i - rc)) for i in range(rows) for j in range(cols) if (i, j) != (rc, cc)]
        return np.array(out, dtype=float)
    for i in range(n - 1):
        if shape == "cross":
            k, arm = i // 4 + 1, i % 4
            out.append(((0.0, k, 0.0), (0.0, -k, 0.0), (0.0, 0.0, k), (0.0, 0.0, -k))[arm])
        elif shape == "line":
            k, side = i // 2 + 1, 1.0 if i % 2 == 0 else -1.0
            out.append((0.0, side * k, 0.0))
        elif shape == "column":
            out.append((-(i + 1.0), 0.0, 0.0))
        else:  # vee
            k, side = i // 2 + 1, 1.0 if i % 2 == 0 else -1.0
            out.append((-float(k), side * k, 0.0))
    return np.array(out, dtype=float)


def _draw_spacing(
    family: Family, rng: np.random.Generator, tunnel: Tunnel, slots: Array, params: dict[str, Any]
) -> float:
    """The formation spacing: for a range, uniform over it below the largest spacing that keeps
    ``wall_clearance_m`` (one draw, a fraction of the range, whatever the cap); a fixed value or
    a choice is taken as drawn. ``fits`` says whether the clearance is kept."""
    f = family.formation
    need = f.wall_clearance_m
    if isinstance(f.spacing_m, tuple):
        lo, hi = f.spacing_m
        cap = _largest_fitting_spacing(tunnel, slots, lo, hi, need)
        u = float(rng.uniform())
        spacing = round(lo + u * (max(cap, lo) - lo), 3)
    else:
        spacing = _draw(rng, f.spacing_m)
        cap = spacing
    clearance = formation_clearance(tunnel, slots, spacing)
    params.update(
        spacing_m=spacing,
        spacing_cap_m=round(cap, 3),
        formation_clearance_m=round(clearance, 3),
        fits=bool(clearance >= need),
    )
    return spacing


def _largest_fitting_spacing(tunnel: Tunnel, slots: Array, lo: float, hi: float, need: float) -> float:
    if formation_clearance(tunnel, slots, hi) >= need:
        return hi
    if formation_clearance(tunnel, slots, lo) < need:
        return lo
    a, b = lo, hi
    for _ in range(_FIT_STEPS):
        mid = 0.5 * (a + b)
        a, b = (mid, b) if formation_clearance(tunnel, slots, mid) >= need else (a, mid)
    return a


def formation_clearance(tunnel: Tunnel, slots: Array, spacing_m: float) -> float:
    """Least distance from a slot to the wall (m, centre to wall) over leader positions along the
    centreline, the formation turned with the leader's heading and scaled by σ = R(t)/R_b (the
    generated missions' r_ref = R_b); slots outside the bore's two ends are not counted."""
    t = np.linspace(0.0, 1.0, _FIT_SAMPLES)
    lead = tunnel.centreline(t)
    tan = tunnel.tangent(t)
    heading = np.arctan2(tan[:, 1], tan[:, 0])
    sigma = tunnel.radius(t) / tunnel.base_radius_m
    off = slots[None, :, :] * spacing_m * sigma[:, None, None]
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    p = lead[:, None, :] + np.stack(
        [c * off[..., 0] - s * off[..., 1], s * off[..., 0] + c * off[..., 1], off[..., 2]], -1
    )
    q = tunnel.closest(p)
    inside = q.in_section
    return float(q.d_wall[inside].min()) if inside.any() else math.inf


def _draw_obstacles(
    family: Family, rng: np.random.Generator, tunnel: Tunnel, base: ObstaclesConfig, seed: int, params: dict[str, Any]
) -> ObstaclesConfig:
    """Bands spread over the bore between the end margins; the count split by width and held
    within each band's capacity (:func:`_band_capacity`; the excess moved to bands with room, else
    dropped). Should the seed still not place a layout, its densest band loses one obstacle at a
    time. Both are recorded in ``obstacles_dropped``."""
    f = family.obstacles
    count = _draw_int(rng, f.count)
    radius = _draw(rng, f.radius_m)
    spacing = round(2.0 * radius + _draw(rng, f.min_gap_m), 3)
    fraction = _draw(rng, f.radial_fraction_max)
    n_bands = _draw_int(rng, f.bands)
    usable = max(tunnel.length_m - 2.0 * END_MARGIN_M, 0.0)
    seg = usable / n_bands
    spans = []
    for i in range(n_bands):
        width = seg * _draw(rng, f.band_fill)
        start = END_MARGIN_M + i * seg + float(rng.uniform()) * (seg - width)
        spans.append((math.ceil(start * 1e3) / 1e3, math.floor((start + width) * 1e3) / 1e3))  # mm, inward
    counts = _split(count, [b - a for a, b in spans])
    caps = [_band_capacity(tunnel, a, b, fraction, spacing) for a, b in spans]
    counts, dropped = _fit_counts(counts, caps)
    while True:
        bands = tuple(ObstacleBand(c, a, b) for c, (a, b) in zip(counts, spans, strict=True) if c > 0)
        try:
            generate_obstacles(tunnel, bands, radius, fraction, spacing, seed)
            break
        except ObstacleLayoutError:
            dense = max(range(n_bands), key=lambda k: counts[k] / max(spans[k][1] - spans[k][0], 1e-9))
            counts[dense] -= 1
            dropped += 1
    params.update(
        obstacles=sum(counts),
        obstacles_dropped=dropped,
        obstacle_radius_m=radius,
        obstacle_min_spacing_m=spacing,
        radial_fraction_max=fraction,
        bands=n_bands,
    )
    return dataclasses.replace(
        base,
        radius_m=radius,
        bands=tuple(ObstacleBandConfig(b.count, b.from_m, b.to_m) for b in bands),
        radial_fraction_max=fraction,
        min_spacing_m=spacing,
    )


def _band_capacity(tunnel: Tunnel, from_m: float, to_m: float, fraction: float, spacing_m: float) -> int:
    """The most obstacles a band is given: their exclusion spheres (diameter ``spacing_m``) fill at
    most :data:`FILL_MAX` of the volume their centres may take (the band's slab of the disc of
    radius ``fraction·R``, at its narrowest, grown by ``spacing_m``/2), far below where random
    placement jams (38 % in 3D), so the seeded rejection sampler places them at its first tries."""
    if spacing_m <= 0.0:
        return 1 << 30
    radius = float(tunnel.radius(tunnel.param_at(np.linspace(from_m, to_m, 9))).min())
    half = 0.5 * spacing_m
    volume = (to_m - from_m + spacing_m) * math.pi * (fraction * radius + half) ** 2
    return int(FILL_MAX * volume / (4.0 / 3.0 * math.pi * half**3))


def _fit_counts(counts: list[int], caps: list[int]) -> tuple[list[int], int]:
    """Counts within the capacities: a band's excess goes to the band with the most room left
    (ties: the first), and what no band has room for is dropped. Returns (counts, dropped)."""
    out = [min(c, k) for c, k in zip(counts, caps, strict=True)]
    excess = sum(counts) - sum(out)
    while excess > 0:
        room = [k - c for c, k in zip(out, caps, strict=True)]
        best = max(range(len(out)), key=lambda i: room[i])
        if room[best] <= 0:
            break
        out[best] += 1
        excess -= 1
    return out, excess


def _split(total: int, weights: list[float]) -> list[int]:
    """``total`` split in proportion to ``weights`` (largest remainders; ties to the first)."""
    w = np.asarray(weights, dtype=float)
    share = total * w / w.sum() if w.sum() > 0 else np.full(len(w), total / len(w))
    out = np.floor(share).astype(int)
    for k in np.argsort(-(share - out), kind="stable")[: total - int(out.sum())]:
        out[k] += 1
    return [int(c) for c in out]


# --- staging --------------------------------------------------------------------------------------
def staging_points(tunnel: Tunnel, n: int, distance_m: float, spacing_m: float, clearance_m: float) -> Array:
    """Staging points ``(n, 3)``: rows across the bore's disc extended before the entrance (at the
    axis' height), ``spacing_m`` apart, each at least ``clearance_m`` inside the extended wall;
    the first row ``distance_m`` before the entrance plane with the leader's point (index 0) on
    the axis and an odd count, further rows ``spacing_m`` further back, centred. Rounded to the cm
    (1 cm of the clearance is kept for it)."""
    c0 = tunnel.centreline(0.0)
    tan, lat, _ = tunnel.frame(0.0)
    half = tunnel.base_radius_m - clearance_m - 0.01
    per_row = int(math.floor(2.0 * half / spacing_m)) + 1
    first = min(n, per_row if per_row % 2 else per_row - 1)
    across = [[0.0] + [(k // 2 + 1) * (1.0 if k % 2 == 0 else -1.0) for k in range(first - 1)]]
    left = n - first
    while left > 0:
        take = min(left, per_row)
        across.append([j - (take - 1) / 2.0 for j in range(take)])
        left -= take
    points = [
        c0 - (distance_m + row * spacing_m) * tan + a * spacing_m * lat for row, line in enumerate(across) for a in line
    ]
    return np.round(np.array(points, dtype=float), 2)


def _assign(slots: Array, leader: int, spacing_m: float, staging: Array, tunnel: Tunnel) -> list[int]:
    """Staging point of each vehicle: the leader's on the axis, the followers' by the least total
    squared distance to their slots around the leader there (fewer crossing paths at form-up)."""
    from scipy.optimize import linear_sum_assignment

    tan, lat, up = tunnel.frame(0.0)
    rel = slots * spacing_m
    target = staging[0] + rel[:, :1] * tan + rel[:, 1:2] * lat + rel[:, 2:3] * up
    followers = [i for i in range(len(slots)) if i != leader]
    cost = ((target[followers, None, :] - staging[None, 1:, :]) ** 2).sum(-1)
    rows, cols = linear_sum_assignment(cost)
    order = [0] * len(slots)
    order[leader] = 0
    for r, c in zip(rows, cols, strict=True):
        order[followers[r]] = int(c) + 1
    return order


def _time_limit(base: Mission, tunnel: Tunnel, distance_m: float) -> float:
    """The base mission's limit scaled by the nominal mission time: form-up (its timeout), then
    the leader's path (staging distance and arc) at cruise; the article's geometry keeps its 240 s."""
    cruise, formup = base.leader.cruise_speed_mps, base.formation.formup_timeout_s
    nominal = formup + (distance_m + tunnel.length_m) / cruise
    return round(base.control.time_limit_s * nominal / _nominal_time(base), 1)


@functools.lru_cache(maxsize=16)
def _nominal_time(base: Mission) -> float:
    tunnel = base.build_world().tunnel
    back = float(np.linalg.norm(np.asarray(base.leader_vehicle.staging_m) - tunnel.centreline(0.0)))
    return base.formation.formup_timeout_s + (back + tunnel.length_m) / base.leader.cruise_speed_mps
