"""What the pilot sees of the swarm at one instant: produced by the flight runner, drawn by the
live view (``swarmgcs.runtime.liveview``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Role = Literal["leader", "follower"]


@dataclass(frozen=True)
class VehicleStatus:
    """One vehicle's row.

    ``link_ok`` is the link layer's verdict (heartbeats arriving); ``telemetry_age_s`` the time
    since the last telemetry message, s. ``error_m`` is the formation error, m (None before it is
    known, e.g. for the leader); ``triggers`` the count of event-triggered transmissions;
    ``setpoint_rate_hz`` the rate setpoints are being sent at; ``flags`` short upper-case words
    such as ``FAILSAFE`` or ``CRASHED``.

    Raises:
        ValueError: unknown role, negative age/triggers/rate.
    """

    id: int
    role: Role
    link_ok: bool
    telemetry_age_s: float
    mode: str
    armed: bool
    error_m: float | None
    triggers: int
    setpoint_rate_hz: float
    flags: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.role not in ("leader", "follower"):
            raise ValueError(f"vehicle {self.id}: role must be 'leader' or 'follower', got {self.role!r}")
        if self.telemetry_age_s < 0 or self.triggers < 0 or self.setpoint_rate_hz < 0:
            raise ValueError(f"vehicle {self.id}: age, triggers and setpoint rate must be >= 0")


@dataclass(frozen=True)
class SwarmStatus:
    """What the pilot sees at one instant: mission name, phase, mission time (s), the leader's
    progress through the tunnel (0 at the entrance to 1 at the exit; clamped for display), one
    :class:`VehicleStatus` per vehicle in display order, and an optional one-line message."""

    mission: str
    phase: str
    mission_time_s: float
    leader_progress: float
    vehicles: tuple[VehicleStatus, ...]
    message: str = ""
