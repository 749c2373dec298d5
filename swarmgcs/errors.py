"""One error hierarchy for the whole project, rooted in :class:`SwarmgcsError`.

Every error a user can meet carries a message they can act on; the CLI prints it on one line
and exits with the error's ``exit_status``.
"""

from __future__ import annotations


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


class TransportError(SwarmgcsError):
    """A MAVLink link URL is malformed, or its socket or serial device cannot be opened.

    The message is one line naming the URL and what is wrong (for a bad URL, also the accepted
    forms).
    """


class RecorderError(SwarmgcsError):
    """The run record cannot be written: the run folder or a log file cannot be created, a log of
    that name already exists (a previous run is never overwritten), or the recorder is misused
    (closed, unknown vehicle, not one whole MAVLink frame)."""
