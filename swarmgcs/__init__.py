"""swarmgcs: a ground station that flies a multicopter swarm in formation through tunnels.

Layout (the folders are the architecture; imports go one way, down this list, and
``tests/test_layers.py`` holds them to it):

- ``swarmgcs.world``      the tunnel, the obstacles and the frame conversions (pure geometry)
- ``swarmgcs.mission``    typed, immutable mission configuration (the YAML loader imported only to load)
- ``swarmgcs.record``     the per-tick trajectory a flight leaves, and its files
- ``swarmgcs.core``       the control core: pure, vectorised numpy functions over ``(..., N, 3)``
- ``swarmgcs.mavlink``    one vehicle's MAVLink link, sans-IO
- ``swarmgcs.autopilots`` PX4 and ArduPilot strategies behind one interface
- ``swarmgcs.bus``        the swarm's state bus between agents
- ``swarmgcs.sim``        the in-process simulator, metrics, benchmark and plots (beside ``flight``)
- ``swarmgcs.flight``     the ground station's mission phases and control loop, sans-IO
- ``swarmgcs.runtime``    the asyncio code that moves the bytes, records and shows the flight
- ``swarmgcs.cli``        the thin command-line front end
"""

__version__ = "0.1.0"
