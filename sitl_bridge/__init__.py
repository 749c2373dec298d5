"""sitl_bridge: a MAVLink point-mass vehicle emulator that clients take for PX4 or ArduPilot SITL.

N point-mass copters (the article's §2.1 dynamics from :mod:`swarmgcs.core.dynamics`) in one
asyncio process, each its own MAVLink 2 system (sysid 1..N, compid 1) on the ports the real
simulators use, loopback only:

- PX4 personality: instance i sends from UDP ``14580+i`` to ``127.0.0.1:14540+i`` (client:
  ``udpin:127.0.0.1:14540+i``) and a GCS link from ``18570+i`` to ``127.0.0.1:14550``.
- ArduPilot personality: TCP servers on ``127.0.0.1:5760+10·i`` and ``5762+10·i``.

Python API::

    from sitl_bridge import Bridge, BridgeConfig
    cfg = BridgeConfig(count=5, personality="px4", speedup=10.0, homes_m=(...),
                       origin=GeoOrigin(...))
    bridge = Bridge(cfg)
    await bridge.start()
    v = bridge.vehicles[i]  # position_m, velocity_m (mission frame), armed, mode_name, landed,
                            # crashed, crash_reason, statustexts, events, counters
    bridge.now_s, bridge.lag_s, bridge.slip_wall_s, bridge.urls()
    await bridge.stop()

    with Bridge(cfg) as bridge:  # sync form: its own event loop in a background thread (tests)
        ...

    cfg = config_from_mission(load_mission(path), base=BridgeConfig(...))   # homes, origin, world

A ground station that starts the emulator itself needs only ``emulator_urls(personality, count,
port_offset)`` (where to connect) and ``bridge_for_mission(mission, personality, speedup, ...)``
(an in-process emulator, not started), from :mod:`sitl_bridge.embed`.

Times are simulated seconds: at ``speedup`` K, COM_OF_LOSS_T, GUID_TIMEOUT and the heartbeat
failsafes count simulated time, so a client must scale its own timers by K. The protocol logic
is sans-IO (:class:`sitl_bridge.autopilot.Autopilot`, :class:`sitl_bridge.sim.SwarmSim`): drive
it with bytes and step it without sockets. See ``docs/sitl_bridge.md``.
"""

from __future__ import annotations

from .bridge import Bridge
from .config import (
    BridgeConfig,
    DynamicsConfig,
    FaultConfig,
    LinkFault,
    LinkFaultRule,
    PortPlan,
    TimingConfig,
    VehicleFailure,
)
from .embed import bridge_for_mission, emulator_urls, lockstep_port
from .mission_config import config_from_mission
from .sim import SwarmSim

__all__ = [
    "Bridge",
    "BridgeConfig",
    "DynamicsConfig",
    "FaultConfig",
    "LinkFault",
    "LinkFaultRule",
    "PortPlan",
    "TimingConfig",
    "VehicleFailure",
    "SwarmSim",
    "config_from_mission",
    "bridge_for_mission",
    "emulator_urls",
    "lockstep_port",
]
