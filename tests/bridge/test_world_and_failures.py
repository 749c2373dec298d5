"""Collisions with the mission's world crash a vehicle; injected failures fire on time."""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np
import pytest

from sitl_bridge.config import FaultConfig, VehicleFailure
from sitl_bridge.mav import mavlink as M
from sitl_bridge.mission_config import config_from_mission
from swarmgcs.mission import load_mission
from swarmgcs.world.frames import NedFrame

from .helpers import Driver, px4_cfg

MISSION = "missions/tunnel.yaml"
POS_ONLY = 0x0DF8
TICK = 0.01


def _fly_to(d: Driver, sysid: int, ned, seconds: float, stop=None) -> None:
    sp = lambda: d.send(  # noqa: E731
        M.MAVLink_set_position_target_local_ned_message(0, sysid, 1, 1, POS_ONLY, *ned, 0, 0, 0, 0, 0, 0, 0, 0),
        sysid,
    )
    for _ in range(int(seconds / 0.5)):
        d.run(0.5, every=sp)
        if stop is not None and stop():
            return


def _takeoff_offboard(d: Driver, sysid: int, alt_m: float) -> None:
    d.heartbeat(sysid=sysid)
    assert d.command(176, 1, 6, 0, sysid=sysid).result == 0
    _fly_to(d, sysid, (0, 0, -alt_m), 0.5)
    assert d.command(400, 1, sysid=sysid).result == 0
    _fly_to(d, sysid, (0, 0, -alt_m), 15.0)


def test_mission_homes_are_each_vehicles_own_ned_origin():
    mission = load_mission(MISSION)
    cfg = config_from_mission(mission, px4_cfg(), personality="px4")
    d = Driver(cfg)
    d.run(0.2)
    for v in mission.vehicles:
        ap = d.vehicle(v.id)
        assert ap.position_m == pytest.approx(v.home_m)
        n, _ = ap.ned()
        assert n == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)  # LOCAL_NED origin = its own home
        frame = NedFrame.from_geodetic_home(*ap.home_geodetic, mission.origin.geo())
        assert frame.home_m == pytest.approx(v.home_m, abs=1e-3)
    assert cfg.dynamics.a_max_mps2 == mission.limits.a_max_mps2


def test_collision_with_an_obstacle_crashes_disarms_falls_and_says_what_it_hit():
    mission = load_mission(MISSION)
    cfg = config_from_mission(mission, px4_cfg(), personality="px4")
    d = Driver(cfg)
    ap = d.vehicle(3)
    _takeoff_offboard(d, 3, 20.0)
    assert not ap.crashed and ap.position_m[2] == pytest.approx(20.0, abs=0.1)
    centre = cfg.world.obstacles.centres_m[0]
    _fly_to(d, 3, tuple(ap.ned_frame.position_to_ned(centre)), 40.0, stop=lambda: ap.crashed)
    assert ap.crashed and ap.crash_reason == "obstacle 0"
    assert any("Crash: hit obstacle 0" in t for t in d.texts())
    assert np.linalg.norm(np.array(ap.position_m) - centre) < 1.0 + 0.5 + 0.2
    assert not ap.armed
    d.run(5.0)
    assert ap.landed and ap.position_m[2] == pytest.approx(0.0)  # fell to the ground
    assert d.command(400, 1, sysid=3).result != 0  # a crashed vehicle does not re-arm
    others = [d.vehicle(i) for i in (1, 2, 4, 5)]
    assert not any(o.crashed for o in others)


class _Contacts(NamedTuple):
    obstacle: np.ndarray
    wall: np.ndarray
    uav: np.ndarray


class _WallAbove:
    """A stub world: a ceiling at z = 3 m, and vehicles closer than 1 m touch."""

    def contacts(self, p):
        p = np.asarray(p)
        n = len(p)
        uav = np.full(n, -1)
        for i in range(n):
            for k in range(n):
                if i != k and np.linalg.norm(p[i] - p[k]) < 1.0:
                    uav[i] = k
        return _Contacts(np.full(n, -1), p[:, 2] >= 3.0, uav)


def test_wall_contact_crash_text():
    d = Driver(px4_cfg(world=_WallAbove()))
    ap = d.vehicle()
    _takeoff_offboard(d, 1, 5.0)
    assert ap.crashed and ap.crash_reason == "tunnel wall"
    assert ap.position_m[2] < 3.05


def test_vehicle_contact_crash_names_the_other_vehicle():
    d = Driver(px4_cfg(count=2, homes_m=((0, 0, 0), (0, 2.0, 0)), world=_WallAbove()))
    _takeoff_offboard(d, 1, 2.0)
    a, b = d.vehicle(1), d.vehicle(2)
    _fly_to(d, 1, (0, -2.0, -0.6), 10.0, stop=lambda: a.crashed)  # east = mission -y: over b
    assert a.crashed and a.crash_reason == "vehicle 2"
    assert not b.crashed  # b is disarmed on the ground: not flying, not crashed


@pytest.mark.parametrize("kind", ["motor", "power"])
def test_injected_failure_at_given_time(kind):
    cfg = replace(px4_cfg(), faults=FaultConfig(failures=(VehicleFailure(1, 20.0, kind),)))
    d = Driver(cfg)
    ap = d.vehicle()
    _takeoff_offboard(d, 1, 5.0)
    assert d.sim.now_s < 20.0 and ap.armed
    d.run(20.0 - d.sim.now_s - TICK)
    assert ap.armed
    d.run(2 * TICK)
    assert not ap.armed and ap.crashed and ap.crash_reason == f"{kind} failure"
    assert [t for t, what in ap.events if what == "crash"] == [pytest.approx(20.0, abs=TICK + 1e-9)]
    out = d.run(3.0)  # falls 5 m in ~1 s
    assert ap.landed and ap.position_m[2] == 0.0
    if kind == "power":
        assert out == [] and not ap.powered  # silent
    else:
        assert d.last("HEARTBEAT", out).system_status == M.MAV_STATE_EMERGENCY


def test_hitting_the_ground_hard_crashes_but_landing_does_not():
    d = Driver(px4_cfg())
    ap = d.vehicle()
    _takeoff_offboard(d, 1, 6.0)
    d.run(
        3.0,
        every=lambda: d.send(
            M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, 0, 0, 8.0, 0, 0)
        ),
    )  # 8 m/s² down, no flare (PX4 SIH drag 1 /s caps the sink at a/drag: 3 m/s² stops at 3 m/s)
    assert ap.crashed and ap.crash_reason.startswith("the ground at")
    d2 = Driver(px4_cfg())
    _takeoff_offboard(d2, 1, 3.0)
    d2.command(M.MAV_CMD_NAV_LAND)
    d2.run(10.0)
    assert d2.vehicle().landed and not d2.vehicle().crashed


def test_mission_emulator_section_faults_follow_cli_faults():
    import types

    mission = load_mission(MISSION)
    section = {"failures": [{"vehicle": 3, "at_s": 5.0}], "links": [{"vehicle": 1, "loss": 1.0}]}
    with_section = types.SimpleNamespace(
        **{f: getattr(mission, f) for f in ("vehicles", "limits", "origin", "autopilot")},
        build_world=mission.build_world,
        emulator=section,
    )
    base = replace(px4_cfg(), faults=FaultConfig(failures=(VehicleFailure(2, 1.0, "power"),)))
    cfg = config_from_mission(with_section, base)
    assert [f.vehicle for f in cfg.faults.failures] == [2, 3]
    assert cfg.faults.link_fault(1, 0, "up").loss == 1.0
