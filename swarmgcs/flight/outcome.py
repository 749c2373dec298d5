"""How a flight ended, and the exit status that says so."""

from __future__ import annotations

import enum

from swarmgcs.errors import SwarmgcsError


class Outcome(enum.Enum):
    """The end of a flight; ``value`` is the process exit status."""

    COMPLETED = 0  #: every vehicle reached the goal and finished (landed or holding)
    FAILED = 1  #: a refused or unanswered command, a lost vehicle, the time limit
    CONNECT_FAILED = 3  #: a vehicle never answered
    INTERRUPTED = 130  #: Ctrl+C (128 + SIGINT), after the safe stop
    TERMINATED = 143  #: SIGTERM (128 + SIGTERM), after the safe stop


class FlightError(SwarmgcsError):
    """Ends the mission: the runner commands every airborne vehicle to a safe stop first."""

    def __init__(self, message: str, outcome: Outcome = Outcome.FAILED) -> None:
        super().__init__(message)
        self.outcome = outcome
        self.exit_status = outcome.value
