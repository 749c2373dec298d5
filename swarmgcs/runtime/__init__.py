"""Asyncio runtime of ``swarmgcs fly`` and ``swarmgcs agent``: one flight session
(:mod:`swarmgcs.runtime.session`) and what it is made of: byte transports, the per-run record,
the live view.

The asyncio layer only moves bytes and runs timers; MAVLink protocol logic lives in sans-IO
objects elsewhere. Import the submodules directly (``swarmgcs.runtime.transport`` ...): rich is
only imported by :mod:`swarmgcs.runtime.liveview`.
"""
