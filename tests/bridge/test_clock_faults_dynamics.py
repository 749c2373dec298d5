"""Lock-step clock, byte-channel faults and the fleet's physics (point mass and fitted plants)."""

from __future__ import annotations

import numpy as np
import pytest

from sitl_bridge.clock import LockstepClock
from sitl_bridge.config import DynamicsConfig, LinkFault
from sitl_bridge.faults import FaultyPipe
from sitl_bridge.vehicle import GRAVITY_MPS2, Fleet


class FakeWall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_lockstep_runs_whole_steps_at_speedup():
    wall = FakeWall()
    c = LockstepClock(step_s=0.01, speedup=10.0, wall=wall)
    c.start()
    wall.t += 0.0049  # 49 ms sim: 4 whole steps due
    n = c.steps_due()
    assert n == 4
    for _ in range(n):
        c.advance()
    assert c.now_s == pytest.approx(0.04)
    wall.t += 0.001
    assert c.steps_due() == 1
    c.advance()
    assert c.slip_wall_s == 0.0


def test_slow_host_slows_sim_time_instead_of_skipping_steps():
    wall = FakeWall()
    c = LockstepClock(step_s=0.01, speedup=1.0, wall=wall)
    c.start()
    ran = 0
    for _ in range(10):
        wall.t += 0.5  # each loop iteration takes 500 ms of wall time
        n = c.steps_due()
        for _ in range(n):
            c.advance()
            ran += 1
    # Never more than the burst limit (min(200 ms wall, 0.1 s sim) = 10 steps) per iteration,
    # every step run in order.
    assert ran == c.steps == 10 * 10
    assert c.now_s == pytest.approx(1.0)
    assert c.slip_wall_s == pytest.approx(5.0 - 1.0, abs=1e-6)  # wall time lost for good
    assert c.lag_s == 0.0  # re-anchored: not "behind", just slower


def test_faulty_pipe_loss_is_seeded_and_about_right():
    a = FaultyPipe(LinkFault(loss=0.3), seed=7)
    b = FaultyPipe(LinkFault(loss=0.3), seed=7)
    pa = [bool(a.push(b"x", 0.0)) for _ in range(5000)]
    pb = [bool(b.push(b"x", 0.0)) for _ in range(5000)]
    assert pa == pb
    assert 0.27 <= a.dropped / 5000 <= 0.33


def test_faulty_pipe_latency_keeps_order_and_outage_drops():
    p = FaultyPipe(LinkFault(latency_s=0.1, outages_s=((1.0, 2.0),)), seed=0)
    assert p.push(b"a", 0.00) == [] and p.push(b"b", 0.01) == []
    assert p.due(0.099) == []
    assert p.due(0.10) == [b"a"]
    assert p.due(0.2) == [b"b"]
    assert p.push(b"c", 1.5) == [] and p.dropped == 1  # in the window
    p.push(b"d", 0.95)  # sent before the window, due inside it: lost
    assert p.due(1.05) == [] and p.dropped == 2
    p.push(b"e", 2.0)
    assert p.due(2.1) == [b"e"]


def test_fleet_stays_on_ground_until_upward_command():
    # The ideal point mass, so the climb is the analytic ½·a·t² = 1 m (ground contact is the test).
    f = Fleet(np.zeros((1, 3)), DynamicsConfig(plant="ideal"))
    f.thrust[:] = True
    f.a_cmd[:] = (3.0, 0.0, 0.0)  # horizontal only: no lift-off, no sliding
    for _ in range(100):
        f.step(0.01)
    assert f.landed[0] and np.allclose(f.p, 0.0)
    f.a_cmd[:] = (0.0, 0.0, 2.0)
    for _ in range(100):
        f.step(0.01)
    assert not f.landed[0] and f.p[0, 2] == pytest.approx(1.0, abs=0.02)


def test_fleet_saturates_acceleration_and_speed():
    f = Fleet(np.array([[0, 0, 10.0]]), DynamicsConfig(plant="ideal", v_max_mps=3.0, a_max_mps2=2.0))
    f.landed[:] = False
    f.ground_z[:] = 0.0  # homes given airborne here; the ground is at z = 0
    f.thrust[:] = True
    f.a_cmd[:] = (50.0, 0.0, 0.0)
    f.step(0.5)
    assert f.v[0, 0] == pytest.approx(1.0)  # a_max 2 m/s² for 0.5 s
    for _ in range(10):
        f.step(0.5)
    assert np.linalg.norm(f.v[0]) == pytest.approx(3.0)


def test_fleet_flies_the_px4_fit_delay_then_lag_with_drag():
    f = Fleet(np.array([[0, 0, 10.0]]), DynamicsConfig())  # default: PX4's fit
    assert f.plant_model(0).name == "px4_sih"
    f.landed[:] = False
    f.ground_z[:] = 0.0  # homes given airborne here; the ground is at z = 0
    f.thrust[:] = True
    f.a_cmd[:] = (1.0, 0.0, 0.0)
    for _ in range(13):  # the 0.13 s horizontal delay: nothing yet
        f.step(0.01)
    assert f.a[0, 0] == pytest.approx(0.0, abs=1e-9)
    for _ in range(6):  # then one τ = 0.06 s of lag; gain 1.03
        f.step(0.01)
    assert f.a[0, 0] + 1.0 * f.v[0, 0] == pytest.approx(1.03 * (1 - np.exp(-1)), abs=0.05)
    for _ in range(500):  # 5 s later: drag 1 /s holds it at ~gain·u / drag
        f.step(0.01)
    assert f.v[0, 0] == pytest.approx(1.03, abs=0.02)


def test_fleet_falls_with_motors_off_and_wind_pulls():
    f = Fleet(np.array([[0, 0, 20.0], [0, 5, 20.0]]), DynamicsConfig(wind_mps=(2.0, 0, 0)))
    f.landed[:] = False
    f.ground_z[:] = 0.0  # homes given airborne here; the ground is at z = 0
    f.thrust[:] = [False, True]
    for _ in range(100):
        f.step(0.01)
    assert f.p[0, 2] == pytest.approx(20.0 - 0.5 * GRAVITY_MPS2, abs=0.1)
    # PX4's drag (1 /s) pulls it toward the wind: 2·(1 − e⁻¹) after 1 s; its fitted vertical bias
    # (0.019 m/s² down with zero setpoint) sinks it by 1 cm meanwhile.
    assert f.v[1, 0] == pytest.approx(2.0 * (1 - np.exp(-1)), abs=0.05)
    assert f.p[1, 2] == pytest.approx(20.0, abs=0.02)


def test_fleet_steps_vehicles_on_different_plants():
    f = Fleet(np.array([[0, 0, 10.0], [0, 5, 10.0], [0, 9, 10.0]]), DynamicsConfig(), "ardupilot")
    assert [f.plant_model(i).name for i in range(3)] == ["ardupilot_guided"] * 3
    f.use_plant(1, "ardupilot")
    f.landed[:] = False
    f.ground_z[:] = 0.0
    f.thrust[:] = True
    f.a_cmd[:] = (2.0, 0.0, 0.0)
    for _ in range(300):
        f.step(0.01)
    # GUID_OPTIONS 0's fit hides the drag; GUID_OPTIONS 48's shows it; 0 and 2 fly the same.
    assert f.v[0, 0] > 5.0 and f.v[1, 0] < 4.5 and f.v[2, 0] == f.v[0, 0]
    assert [f.plant_model(i).name for i in range(3)] == ["ardupilot_guided", "ardupilot", "ardupilot_guided"]


def test_position_noise_is_seeded_and_reported_only():
    f1 = Fleet(np.zeros((1, 3)), DynamicsConfig(position_noise_m=0.5, seed=3))
    f2 = Fleet(np.zeros((1, 3)), DynamicsConfig(position_noise_m=0.5, seed=3))
    s1 = np.array([f1.measured_position(0) for _ in range(2000)])
    s2 = np.array([f2.measured_position(0) for _ in range(2000)])
    assert np.array_equal(s1, s2)
    assert s1.std(axis=0) == pytest.approx([0.5, 0.5, 0.5], rel=0.1)
    assert np.allclose(f1.p, 0.0)


def test_port_plan_refuses_px4_schemes_that_share_a_port():
    from sitl_bridge.config import BridgeConfig, PortPlan

    BridgeConfig(count=10, personality="px4")  # instances 0..9: fine, as on PX4 SITL
    with pytest.raises(ValueError, match="instance 10's offboard link would share port 14550"):
        BridgeConfig(count=11, personality="px4")
    BridgeConfig(count=39, personality="px4", ports=PortPlan(px4_gcs_remote=13550))
    with pytest.raises(ValueError, match="collide"):
        BridgeConfig(count=41, personality="px4", ports=PortPlan(px4_gcs_remote=13550))
    BridgeConfig(count=100, personality="ardupilot")  # 5760 + 10 i: no collisions
    with pytest.raises(ValueError):
        PortPlan(host="0.0.0.0")


def test_fault_config_from_plain_data_as_a_mission_section_would_give_it():
    from sitl_bridge.config import FaultConfig

    fc = FaultConfig.from_mapping(
        {
            "seed": 3,
            "links": [
                {
                    "vehicle": 1,
                    "link": 0,
                    "direction": "up",
                    "loss": 0.2,
                    "latency_s": 0.05,
                    "outages_s": [[10, 15]],
                }
            ],
            "failures": [{"vehicle": 2, "at_s": 30, "kind": "power"}],
        }
    )
    assert fc.seed == 3
    assert fc.link_fault(1, 0, "up") == LinkFault(0.2, 0.05, ((10.0, 15.0),))
    assert fc.link_fault(1, 0, "down").is_clean and fc.link_fault(2, 0, "up").is_clean
    assert fc.failures[0].vehicle == 2 and fc.failures[0].kind == "power"


def test_an_emulator_started_for_more_than_ten_px4_vehicles_moves_their_gcs_link():
    """PX4's scheme puts instance 10's offboard link on the GCS port 14550 (above); a ground
    station that starts the emulator itself moves the GCS link past the offboard block instead
    of refusing a swarm of 11-39 (issue 12 flies grids of up to 25), in process or apart."""
    from pathlib import Path

    from sitl_bridge import bridge_for_mission
    from sitl_bridge.cli import build_parser, config_from_args
    from sitl_bridge.config import PortPlan
    from swarmgcs.mission import load_mission

    assert PortPlan().for_count(10, "px4") == PortPlan()  # as PX4 SITL, up to 10
    assert PortPlan().for_count(40, "ardupilot") == PortPlan()
    assert PortPlan(offset=7).for_count(25, "px4").px4_gcs_remote == 14540 + 25
    path = Path(__file__).resolve().parents[2] / "missions" / "grid25.yaml"
    mission = load_mission(path)
    bridge = bridge_for_mission(mission, "px4", 1.0, port_offset=300)  # refused before: ValueError
    ports = bridge.cfg.ports
    assert ports.px4(24)[0] == (14580 + 24 + 300, 14540 + 24 + 300)  # the offboard links as PX4's
    assert ports.px4(0)[1][1] == 14565 + 300 and all(ports.px4(i)[0][1] != 14865 for i in range(25))
    args = build_parser().parse_args(["--count", "25", "--personality", "px4", "--port-offset", "300"])
    with pytest.raises(ValueError, match="instance 10"):
        config_from_args(args)
    args = build_parser().parse_args(
        ["--count", "25", "--personality", "px4", "--port-offset", "300", "--px4-gcs-port", "14865"]
    )
    assert config_from_args(args).ports == ports
