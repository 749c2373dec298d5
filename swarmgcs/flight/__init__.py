"""The ground station's mission logic, sans-IO: phases, control loop and safe shutdown.

:class:`~swarmgcs.flight.runner.FlightRunner` takes bytes and time in and gives bytes out, like
the MAVLink links it drives; the asyncio runtime (``swarmgcs.runtime``) only moves the bytes and
calls :meth:`FlightRunner.step` on a timer. Tests wire it to the emulator's sans-IO swarm in
memory, with no sockets and no event loop.
"""
