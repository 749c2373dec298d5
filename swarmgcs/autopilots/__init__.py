"""Autopilot strategies: everything PX4 and ArduPilot do differently, behind one interface.

The strategy is chosen from the vehicle's HEARTBEAT (:func:`strategy_for`); no other code
branches on the autopilot.
"""

from __future__ import annotations

from swarmgcs.autopilots.ardupilot import ArduPilotStrategy
from swarmgcs.autopilots.base import AutopilotStrategy, CommandSpec, ParamSpec, UnsupportedAutopilot
from swarmgcs.autopilots.px4 import PX4Strategy
from swarmgcs.mavlink.codec import mavlink
from swarmgcs.mission.schema import AutopilotConfig

__all__ = ["AutopilotStrategy", "CommandSpec", "ParamSpec", "PX4Strategy", "ArduPilotStrategy", "strategy_for"]

_BY_AUTOPILOT = {mavlink.MAV_AUTOPILOT_PX4: PX4Strategy, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: ArduPilotStrategy}


def strategy_for(mav_autopilot: int, cfg: AutopilotConfig, where: str = "") -> AutopilotStrategy:
    """The strategy for a HEARTBEAT's ``autopilot`` field; raises :class:`UnsupportedAutopilot`."""
    try:
        return _BY_AUTOPILOT[mav_autopilot](cfg)
    except KeyError:
        name = mavlink.enums["MAV_AUTOPILOT"].get(mav_autopilot)
        raise UnsupportedAutopilot(
            f"{where}: autopilot {name.name if name else mav_autopilot} is not supported (PX4 or ArduPilot only)"
        ) from None
