"""The public entry for a ground station that starts the emulator itself (``swarmgcs fly``).

Two questions a client asks, answered here so that it needs nothing else of this package:
where to connect for each vehicle (:func:`emulator_urls`, the same ports the real simulators
use), and an in-process emulator for a mission (:func:`bridge_for_mission`). The emulator in
its own process is the ``python -m sitl_bridge`` command line (``docs/sitl_bridge.md``).
"""

from __future__ import annotations

from typing import Any

from .bridge import Bridge
from .config import BridgeConfig, PortPlan
from .mission_config import config_from_mission


def emulator_urls(personality: str, count: int, port_offset: int = 0) -> tuple[str, ...]:
    """The client MAVLink URL of each of ``count`` emulated vehicles (vehicle order), as for real
    SITL: PX4 ``udpin:127.0.0.1:14540+i``, ArduPilot ``tcp:127.0.0.1:5760+10·i``, every port
    shifted by ``port_offset``."""
    ports = PortPlan(offset=port_offset)
    if personality == "px4":
        return tuple(f"udpin:127.0.0.1:{ports.px4(i)[0][1]}" for i in range(count))
    return tuple(f"tcp:127.0.0.1:{ports.ardupilot(i)[0]}" for i in range(count))


def lockstep_port(port_offset: int = 0) -> int:
    """The loopback TCP port of a ``sitl-bridge --lockstep``'s time server (PX4 SITL's simulator
    port 4560, shifted by ``port_offset``)."""
    return PortPlan(offset=port_offset).lockstep_port()


def bridge_for_mission(
    mission: Any, personality: str, speedup: float, port_offset: int = 0, seed: int | None = None
) -> Bridge:
    """An emulator of ``mission``'s vehicles (homes, origin, world) in this process, not started:
    ``await bridge.start()`` / ``await bridge.stop()``. Its URLs are :func:`emulator_urls`'; past
    10 PX4 vehicles their GCS link is moved off 14550 (:meth:`PortPlan.for_count`)."""
    ports = PortPlan(offset=port_offset).for_count(len(mission.vehicles), personality)
    base = BridgeConfig(speedup=speedup, ports=ports)
    return Bridge(config_from_mission(mission, base, seed=seed, personality=personality))
