"""One error hierarchy for the whole project, rooted in :class:`SwarmgcsError`.

Every error a user can meet carries a message they can act on; the CLI prints it on one line
and exits with the error's ``exit_status``.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from typing import TypeVar

S = TypeVar("S")


class SwarmgcsError(Exception):
    """Root of every error swarmgcs raises on purpose."""

    exit_status: int = 1


class MissionError(SwarmgcsError):
    """A mission file is missing, unparsable or invalid.

    The message is one line: ``FILE:LINE: key.path: what is wrong`` (``LINE`` where YAML gives it).
    """

    exit_status = 2

    def __init__(self, file: str, key_path: str, message: str, line: int | None = None) -> None:
        self.file = file
        self.key_path = key_path
        self.line = line
        self.reason = message
        where = f"{file}:{line}" if line is not None else file
        key = f" {key_path}:" if key_path else ""
        super().__init__(f"{where}:{key} {message}")


class UsageError(SwarmgcsError):
    """Bad command-line arguments that argparse could not catch (e.g. a bad seed range)."""

    exit_status = 2


class InfeasibleMission(SwarmgcsError):
    """The pre-flight check (swarmgcs.mission.preflight) found the mission cannot fit its world:
    ``reasons`` holds one line each, with the numbers; the CLI prints one ``preflight:`` line per
    reason and exits 4 (distinct from a bad file, 2, and a failed flight, 1)."""

    exit_status = 4

    def __init__(self, name: str, seed: int, reasons: Iterable[str]) -> None:
        self.reasons = tuple(reasons)
        lines = [f"mission {name}, seed {seed}: refused before flight"] + [f"preflight: {r}" for r in self.reasons]
        super().__init__("\nswarmgcs: ".join(lines))


class TransportError(SwarmgcsError):
    """A MAVLink link URL is malformed, or its socket or serial device cannot be opened.

    The message is one line naming the URL and what is wrong (for a bad URL, also the accepted
    forms).
    """


class SigningKeyError(SwarmgcsError):
    """A MAVLink signing key file is missing, unreadable or not one valid passphrase line. The
    message is one line: ``FILE: signing key: what is wrong``."""

    exit_status = 2


class RecorderError(SwarmgcsError):
    """The run record cannot be written: the run folder or a log file cannot be created, a log of
    that name already exists (a previous run is never overwritten), or the recorder is misused
    (closed, unknown vehicle, not one whole MAVLink frame)."""


class BusError(SwarmgcsError):
    """The consensus bus is misconfigured (a Zenoh endpoint that is malformed or listens on a
    wildcard address, a swarm name that cannot form a key) or a message cannot be encoded
    (values out of the wire format's range). Received bytes that do not decode are counted and
    dropped, never raised."""


class IllegalTransition(SwarmgcsError):
    """A state machine was asked for a transition its table does not hold: a bug in the code that
    drives it (a flight phase entered out of order, a request finished twice). The message names
    the machine, the state it was in, the state asked for and the ones it may go to."""

    def __init__(self, machine: str, from_state: str, to_state: str, allowed: Iterable[str]) -> None:
        self.machine = machine
        self.from_state = from_state
        self.to_state = to_state
        self.allowed = tuple(allowed)
        may = ", ".join(self.allowed) if self.allowed else "nothing (it is final)"
        super().__init__(f"illegal {machine} transition {from_state} -> {to_state} (from {from_state}: {may})")

    @classmethod
    def check(cls, table: Mapping[S, Collection[S]], machine: str, current: S, new: S) -> S:
        """``new`` when ``table[current]`` holds it; raises :class:`IllegalTransition` otherwise."""
        allowed = table[current]
        if new not in allowed:
            raise cls(machine, str(current), str(new), (str(s) for s in allowed))
        return new
