"""A scenario family (issue 12, part 1): typed, frozen ranges a mission generator draws from.

A family file is YAML with a top-level ``family:`` key (its name), loaded by the same loader as
missions, so a bad one fails in one line ``FILE:LINE: key.path: message``. Every drawn quantity
is written in one of three ways:

- a number (a fixed value): ``bend_m: 20.0``;
- a range ``[lo, hi]``, drawn uniformly (integers: every integer from lo to hi alike);
- a list of choices, each alike: ``{one_of: [5.0, 8.0]}``.

``formation.shape`` is a list of shapes to choose from. Units are in the key names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from swarmgcs.mission.fields import param

#: Obstacles stay out of the first and last 10 m of the bore: the formation forms up and enters,
#: and recovers its full size before the goal (§3.1.4 recovery over 35 m), in open bore.
END_MARGIN_M = 10.0


@dataclass(frozen=True)
class OneOf:
    """A choice among numbers, each alike."""

    one_of: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.one_of:
            raise ValueError("one_of: give at least one choice")


@dataclass(frozen=True)
class OneOfInt:
    """A choice among integers, each alike."""

    one_of: tuple[int, ...]

    def __post_init__(self) -> None:
        if not self.one_of:
            raise ValueError("one_of: give at least one choice")


FloatSpec = float | tuple[float, float] | OneOf
IntSpec = int | tuple[int, int] | OneOfInt
Shape = Literal["cross", "line", "column", "vee", "grid"]


def spec_values(spec: FloatSpec | IntSpec) -> tuple[float, ...]:
    """Every value a spec names: the fixed value, both ends of a range, or every choice."""
    if isinstance(spec, (OneOf, OneOfInt)):
        return tuple(spec.one_of)
    if isinstance(spec, tuple):
        return tuple(spec)
    return (spec,)


def spec_bounds(spec: FloatSpec | IntSpec) -> tuple[float, float]:
    """The smallest and the largest value a spec can draw."""
    values = spec_values(spec)
    return min(values), max(values)


def _check(
    obj: object,
    name: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> None:
    """Raise ``ValueError("name: ...")`` unless every value of ``obj.name`` is within bounds and
    a range reads ``[lo, hi]`` with ``lo <= hi``."""
    spec = getattr(obj, name)
    if isinstance(spec, tuple) and spec[0] > spec[1]:
        raise ValueError(f"{name}: a range is [lo, hi] with lo <= hi, got [{spec[0]}, {spec[1]}]")
    for v in spec_values(spec):
        if gt is not None and not v > gt:
            raise ValueError(f"{name}: must be > {gt}, got {v}")
        if ge is not None and not v >= ge:
            raise ValueError(f"{name}: must be >= {ge}, got {v}")
        if lt is not None and not v < lt:
            raise ValueError(f"{name}: must be < {lt}, got {v}")
        if le is not None and not v <= le:
            raise ValueError(f"{name}: must be <= {le}, got {v}")


@dataclass(frozen=True)
class FamilyTunnel:
    """The bore. ``length_m`` is the chord P_s→P_e (Table 1: 80 m; the arc is longer by the bend)."""

    length_m: FloatSpec = 80.0  # Table 1: P_e − P_s
    base_radius_m: FloatSpec = 20.0  # Table 1: R_b
    radius_variation: FloatSpec = 0.3  # Table 1: α_r
    # r_min as a fraction of R_b (Table 1: 15/20), so the floor never exceeds the base radius
    min_radius_fraction: FloatSpec = 0.75
    bend_m: FloatSpec = 20.0  # Table 1: h

    def __post_init__(self) -> None:
        _check(self, "length_m", gt=0.0)
        _check(self, "base_radius_m", gt=0.0)
        _check(self, "radius_variation", ge=0.0, lt=1.0)
        _check(self, "min_radius_fraction", gt=0.0, le=1.0)
        _check(self, "bend_m", ge=0.0)


@dataclass(frozen=True)
class FamilyObstacles:
    """Spheres placed by the mission's seed in bands spread along the bore."""

    count: IntSpec = 15  # §3.1.2: 15 in all
    radius_m: FloatSpec = 1.0  # §3.1.2: r_o
    # surface to surface; the mission's min_spacing_m (centre to centre) is 2 r_o + this
    min_gap_m: FloatSpec = 2.0
    radial_fraction_max: FloatSpec = 0.6  # the article mission's choice
    bands: IntSpec = 5  # §3.1.2: four groups (five bands in missions/tunnel.yaml)
    # each band fills this fraction of its share of the length (the rest is open bore)
    band_fill: FloatSpec = (0.3, 1.0)

    def __post_init__(self) -> None:
        _check(self, "count", ge=0)
        _check(self, "radius_m", gt=0.0)
        _check(self, "min_gap_m", ge=0.0)
        _check(self, "radial_fraction_max", ge=0.0, lt=1.0)
        _check(self, "bands", ge=1)
        _check(self, "band_fill", gt=0.0, le=1.0)


@dataclass(frozen=True)
class FamilyFormation:
    """The formation's shape, size and spacing; the leader is its centre (column: front; V: apex)."""

    shape: tuple[Shape, ...] = ("cross",)  # choices, each alike
    vehicles: IntSpec = 5  # every shape but grid
    grid_rows: IntSpec = 3  # grid: rows (up) × cols (left) in the cross-section
    grid_cols: IntSpec = 3
    spacing_m: FloatSpec = 8.0  # Table 1: d_spacing
    # the outermost slot's least distance to the wall, centre to wall, as the formation shrinks
    # with the bore (σ = R/R_b); the spacing is drawn below the largest that keeps it
    wall_clearance_m: float = param(3.0, ge=0.0)

    def __post_init__(self) -> None:
        if not self.shape:
            raise ValueError("shape: give at least one shape")
        _check(self, "vehicles", ge=2, le=100)
        _check(self, "grid_rows", ge=1, le=10)
        _check(self, "grid_cols", ge=1, le=10)
        _check(self, "spacing_m", gt=0.0)


@dataclass(frozen=True)
class FamilyStaging:
    """Where the vehicles wait, airborne, before the entrance: rows across the bore's disc
    (extended before the entrance, at the axis' height), further rows back along the axis."""

    distance_m: float = param(12.0, gt=0.0)  # the first row (the leader's) before the entrance plane
    spacing_m: float = param(5.0, ge=3.0)  # between vehicles in a row and between rows
    wall_clearance_m: float = param(1.5, ge=0.0)  # to the extended wall


@dataclass(frozen=True)
class Family:
    """A scenario family: the ranges, and the mission everything else comes from."""

    family: str  # the family's name (runs are labelled with it)
    # the mission the rest comes from, relative to this file; None: missions/tunnel.yaml
    base: str | None = None
    tunnel: FamilyTunnel = FamilyTunnel()
    obstacles: FamilyObstacles = FamilyObstacles()
    formation: FamilyFormation = FamilyFormation()
    staging: FamilyStaging = FamilyStaging()

    def __post_init__(self) -> None:
        if not self.family or not all(c.isascii() and (c.isalnum() or c in "-_") for c in self.family):
            raise ValueError("family: use letters, digits, '-' and '_' only")
        if spec_bounds(self.obstacles.count)[1] > 0 and spec_bounds(self.tunnel.length_m)[0] <= 2 * END_MARGIN_M:
            raise ValueError(
                f"tunnel.length_m: obstacles keep {END_MARGIN_M:g} m from each end; a bore of "
                f"{spec_bounds(self.tunnel.length_m)[0]:g} m has no room for them"
            )
        r_lo = spec_bounds(self.tunnel.base_radius_m)[0]
        if r_lo <= self.staging.wall_clearance_m:
            raise ValueError(
                f"staging.wall_clearance_m: {self.staging.wall_clearance_m} leaves no room in a bore of "
                f"radius {r_lo} m (tunnel.base_radius_m)"
            )


ARTICLE_MISSION = Path(__file__).resolve().parents[2] / "missions" / "tunnel.yaml"
