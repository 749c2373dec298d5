"""MAVLink protocol logic of the ground station, free of sockets and clocks (design rule 2).

Callers feed bytes and the time in, and take bytes out; the asyncio runtime only moves them.
"""

import os

# pymavlink picks MAVLink 1 or 2 at import; without this the parser is replaced on the first
# v2 packet and signing state is lost. Must precede every pymavlink import in the project.
os.environ.setdefault("MAVLINK20", "1")
