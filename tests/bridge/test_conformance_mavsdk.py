"""Conformance with MAVSDK (the ``mavsdk`` package, native binding): an independent client.

Connect, wait for health, arm, take off, offboard acceleration, read position, land; each
test checks the vehicle moved as commanded, in the emulator's own state and in what MAVSDK
reads back. Runs at speedup 4 (MAVSDK's own timeouts are wall-clock and generous enough).

Real time, and stall-tolerant by measuring in sim time: the two ``asyncio.sleep`` of 0.5 s are
deliberate settling windows and the 1.5 s one is the window the acceleration is commanded for;
what is asserted is computed from the sim time that window actually covered (``dt`` from the
bridge's clock, the plant's response over that ``dt``), so a slowed host shortens the window
in sim time without breaking the comparison; every other wait is for a state (``_wait_for``).
"""

from __future__ import annotations

import asyncio
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

from sitl_bridge.bridge import Bridge  # noqa: E402
from sitl_bridge.config import BridgeConfig, Personality, TimingConfig  # noqa: E402

from .helpers import free_port_plan  # noqa: E402

pytestmark = pytest.mark.network
SPEEDUP = 4.0


def _plant_speed(model, seconds: float) -> float:
    """North speed a plant reaches from rest under 1 m/s² north for ``seconds``."""
    import numpy as np

    from swarmgcs.core.dynamics import plant_init, plant_step

    s = plant_init(np.zeros((1, 3)), np.zeros((1, 3)), model, 0.01)
    for _ in range(int(round(seconds / 0.01))):
        s, _ = plant_step(s, model, np.array([[1.0, 0.0, 0.0]]), 0.01)
    return float(s.v[0, 0])


async def _wait_for(pred, timeout_wall_s: float, period_s: float = 0.05) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_wall_s:
        if pred():
            return True
        await asyncio.sleep(period_s)
    return pred()


async def _fly(personality: Personality) -> None:
    cfg = BridgeConfig(
        count=1,
        personality=personality,
        speedup=SPEEDUP,
        ports=free_port_plan(),
        timing=TimingConfig(ekf_origin_delay_s=2.0),
        telemetry_rate_hz=20.0,
    )
    bridge = Bridge(cfg)
    await bridge.start()
    ap = bridge.vehicles[0]
    try:
        if personality == "px4":
            url = f"udpin://127.0.0.1:{cfg.ports.px4(0)[0][1]}"
        else:
            url = f"tcpout://127.0.0.1:{cfg.ports.ardupilot(0)[0]}"
        conf = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(conf) as mavsdk:
            await mavsdk.add_any_connection(url)
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            tel, action, offboard = (
                TelemetryAsync(system),
                ActionAsync(system),
                OffboardAsync(system),
            )
            if personality == "ardupilot":
                # ArduPilot streams nothing but HEARTBEAT until asked (SET_MESSAGE_INTERVAL).
                for name in (
                    "set_rate_position",
                    "set_rate_home",
                    "set_rate_in_air",
                    "set_rate_landed_state",
                    "set_rate_battery",
                    "set_rate_health",
                    "set_rate_position_velocity_ned",
                ):
                    await getattr(tel, name)(10.0)

            async def healthy() -> None:
                async for ok in tel.subscribe_health_all_ok():
                    if ok:
                        return

            await asyncio.wait_for(healthy(), timeout=20.0)

            await action.set_takeoff_altitude(3.0)
            await action.arm()
            assert ap.armed
            await action.takeoff()
            assert await _wait_for(lambda: ap.position_m[2] > 2.9, 15.0)

            await offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))
            await offboard.start()
            assert ap.mode_name in ("OFFBOARD", "GUIDED")
            await asyncio.sleep(0.5)
            x0, v0 = ap.position_m[0], ap.velocity_m[0]
            t0 = bridge.now_s
            await offboard.set_acceleration_ned(AccelerationNed(1.0, 0.0, 0.0))  # north = mission +x
            await asyncio.sleep(1.5)
            dt = bridge.now_s - t0
            await offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))
            dv = ap.velocity_m[0] - v0
            # Accelerated as the vehicle's plant does under 1 m/s² for dt (setpoint latency
            # aside): ~dt on ArduPilot's drag-free GUIDED fit, ~1 m/s on PX4 SIH's (drag 1 /s).
            want = _plant_speed(bridge.sim.fleet.plant_model(0), dt)
            assert 0.7 * want <= dv <= 1.05 * want
            assert ap.position_m[0] - x0 > 0.3 * want * dt  # and moved north meanwhile

            pv = await tel.position_velocity_ned()  # moving: MAVSDK's sample lags a little
            assert pv.velocity.north_m_s == pytest.approx(ap.velocity_m[0], abs=0.5)
            assert pv.velocity.north_m_s > 0.5 * want  # moving north in the telemetry too

            await offboard.set_acceleration_ned(AccelerationNed(-1.0, 0.0, 0.0))
            assert await _wait_for(lambda: ap.velocity_m[0] < 0.1, 10.0, 0.005)
            await offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, 0.0))
            await asyncio.sleep(0.5)
            speed = abs(ap.velocity_m[0])
            assert speed < 0.5  # stopped where MAVSDK's setpoints stopped it
            pv = await tel.position_velocity_ned()
            assert pv.position.north_m == pytest.approx(ap.position_m[0], abs=0.1 + speed)
            assert pv.position.down_m == pytest.approx(-ap.position_m[2], abs=0.2)
            assert pv.position.north_m > 2.0  # MAVSDK sees it where it flew: metres north of home
            await offboard.stop()
            await action.land()
            assert await _wait_for(lambda: ap.landed and not ap.armed, 40.0)
            assert ap.position_m[0] > 0.5  # landed where it flew to, not at home
    finally:
        await bridge.stop()


def _fly_in_worker(personality: Personality) -> None:
    asyncio.run(asyncio.wait_for(_fly(personality), timeout=90))


@pytest.fixture(scope="module")
def flights(request):
    """Both flights at once, each in a worker process with its own event loop, bridge and
    MAVSDK (a real-time flight mostly waits: two fit on two cores); each test waits for its own
    and re-raises what failed there."""
    from concurrent.futures import ProcessPoolExecutor

    wanted = [p for p in ("px4", "ardupilot") if any(f"_{p}_" in it.name for it in request.session.items)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        yield {p: pool.submit(_fly_in_worker, p) for p in wanted}


def test_mavsdk_px4_connect_health_arm_takeoff_offboard_land(flights):
    flights["px4"].result(timeout=120)


def test_mavsdk_ardupilot_connect_health_arm_takeoff_offboard_land(flights):
    flights["ardupilot"].result(timeout=120)
