"""swarmgcs: a ground station that flies a multicopter swarm in formation through tunnels.

Layout (the folders are the architecture):

- ``swarmgcs.world``     the tunnel, the obstacles and the frame conversions (pure geometry)
- ``swarmgcs.core``      the control core: pure, vectorised numpy functions over ``(..., N, 3)``
- ``swarmgcs.mission``   typed, immutable mission configuration loaded from YAML
- ``swarmgcs.sim``       the in-process simulator, metrics, benchmark and plots
- ``swarmgcs.cli``       the thin command-line front end
"""

__version__ = "0.1.0"
