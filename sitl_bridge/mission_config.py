"""A :class:`BridgeConfig` from a swarmgcs mission: homes, origin, limits and the world.

Each vehicle's home is its mission ``home_m`` (its own LOCAL_NED origin, as a real vehicle
boots where it stands); the mission's geodetic origin anchors them; ``limits`` bound the point
mass (plant ``ideal``); ``plant`` picks the vehicles' plant and the wind; the world (tunnel +
obstacles placed by ``seed``) crashes vehicles that touch it.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, cast

from .config import BridgeConfig, DynamicsConfig, FaultConfig, Personality
from .guidance import vec3


def config_from_mission(
    mission: Any,
    base: BridgeConfig | None = None,
    seed: int | None = None,
    personality: str | None = None,
) -> BridgeConfig:
    """Mission → bridge config. ``base`` supplies everything the mission does not say."""
    base = base or BridgeConfig()
    vehicles = sorted(mission.vehicles, key=lambda v: v.id)
    ids = [v.id for v in vehicles]
    if ids != list(range(1, len(ids) + 1)):
        raise ValueError(f"mission vehicle ids must be 1..N for the emulator, got {ids}")
    faults = base.faults
    section = getattr(mission, "emulator", None)
    if section is not None and getattr(section, "faults", section) is not None:
        # The mission's faults come after the CLI/API ones: the first matching rule wins.
        extra = FaultConfig.from_mapping(getattr(section, "faults", section))
        faults = FaultConfig(
            base.faults.links + extra.links,
            base.faults.failures + extra.failures,
            base.faults.seed or extra.seed,
        )
    pers = personality or mission.autopilot.personality
    # plant.model "auto" flies each autopilot's fit as its parameters stand (plant None): for
    # ArduPilot that is mission.plant_name(pers) once swarmgcs has set GUID_OPTIONS, and the
    # GUID_OPTIONS-0 fit before (take-off), as the real autopilot is; a named model is forced.
    dyn: DynamicsConfig = replace(
        base.dynamics, v_max_mps=mission.limits.v_max_mps, a_max_mps2=mission.limits.a_max_mps2
    )
    section = getattr(mission, "plant", None)
    if section is not None:
        dyn = replace(
            dyn,
            plant=mission.plant_name(pers) if section.model != "auto" else dyn.plant,
            wind_mps=vec3(section.wind_mps),
            physics_rate_hz=1.0 / section.step_s,
        )
    return replace(
        base,
        count=len(vehicles),
        personality=cast(Personality, pers),
        homes_m=tuple(vec3(v.home_m) for v in vehicles),
        origin=mission.origin.geo(),
        world=mission.build_world(seed),
        dynamics=dyn,
        faults=faults,
        sysids=None if all(v.sysid is None for v in vehicles) else tuple(v.system_id for v in vehicles),
    )
