"""The one place sitl_bridge imports pymavlink, with MAVLink 2 forced on first.

pymavlink picks its wire version when ``mavutil`` is first imported: without ``MAVLINK20=1`` it
starts as MAVLink 1 and swaps the parser object on the first v2 packet, losing signing state
(design rule 5). Every module of the bridge imports the dialect from here, never directly.
The dialect is ``ardupilotmega`` (a superset of ``common``) for both personalities.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message  # noqa: E402

mavutil.set_dialect("ardupilotmega")

#: Vehicle component id, as both autopilots use (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPID = 1


def new_codec(sysid: int, compid: int = AUTOPILOT_COMPID) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser for one link, with robust parsing (bad bytes never raise)."""
    codec = mavlink.MAVLink(file=None, srcSystem=sysid, srcComponent=compid)
    codec.robust_parsing = True
    return codec


__all__ = ["mavlink", "mavutil", "new_codec", "AUTOPILOT_COMPID", "Message"]
