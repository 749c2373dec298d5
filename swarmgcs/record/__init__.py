"""What a flight leaves behind: the per-tick trajectory arrays and their files.

Below both the simulator (:mod:`swarmgcs.sim`) and the flight runner (:mod:`swarmgcs.flight`),
which fill the same :class:`~swarmgcs.record.trajectory.Trajectory`; above nothing but numpy.
"""
