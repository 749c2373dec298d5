"""The mission's phases as data: an enum and the table of legal transitions (issue 14).

A flight goes down one of the sequences below; from every phase but the last the shutdown (safe
stop, then land) is one step away, and the shutdown is final. :func:`advance` is the one place
a phase changes; a transition the table does not hold raises
:class:`~swarmgcs.errors.IllegalTransition`, naming both phases (compare h11's ``_state.py``).

The values are the names the event log has always recorded (``{"kind": "phase", "phase":
"connect"}``); :class:`Phase` is a ``StrEnum``, so ``runner.phase == "formation"`` still holds.
"""

from __future__ import annotations

import enum

from swarmgcs.errors import IllegalTransition


class Phase(enum.StrEnum):
    IDLE = "idle"  #: constructed, not stepped yet (never recorded)
    CONNECT = "connect"  #: wait for every vehicle's heartbeat, pick its autopilot strategy
    PREFLIGHT = "preflight"  #: telemetry streams requested, pre-flight checks passed
    CONFIGURE = "configure"  #: loss-of-setpoint behaviour set and read back, tilt limit read
    LAUNCH = "launch"  #: offboard/guided, arm, take off (in the strategy's order)
    STAGING = "staging"  #: fly to the staging positions
    STAGED = "staged"  #: (agent) hold at the staging point until the bus shows every vehicle at its own
    FORMATION = "formation"  #: form up and traverse the tunnel
    FINISH = "finish"  #: to the landing points and land, or hold
    SHUTDOWN = "shutdown"  #: safe stop, then land, every command acknowledged or retried


#: The phases each phase may go to. Every phase but the shutdown may go to the shutdown (a
#: failure, an interrupt or a lost vehicle); the shutdown is final.
TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.IDLE: (Phase.CONNECT, Phase.SHUTDOWN),
    Phase.CONNECT: (Phase.PREFLIGHT, Phase.SHUTDOWN),
    Phase.PREFLIGHT: (Phase.CONFIGURE, Phase.SHUTDOWN),
    Phase.CONFIGURE: (Phase.LAUNCH, Phase.SHUTDOWN),
    Phase.LAUNCH: (Phase.STAGING, Phase.SHUTDOWN),
    Phase.STAGING: (Phase.STAGED, Phase.FORMATION, Phase.SHUTDOWN),
    Phase.STAGED: (Phase.FORMATION, Phase.SHUTDOWN),
    Phase.FORMATION: (Phase.FINISH, Phase.SHUTDOWN),
    Phase.FINISH: (Phase.SHUTDOWN,),
    Phase.SHUTDOWN: (),
}

#: The ground station's mission (one runner, every vehicle).
GROUND_STATION_SEQUENCE = (
    Phase.CONNECT,
    Phase.PREFLIGHT,
    Phase.CONFIGURE,
    Phase.LAUNCH,
    Phase.STAGING,
    Phase.FORMATION,
    Phase.FINISH,
)
#: One vehicle's agent: the same, holding at its staging point until the swarm is staged.
AGENT_SEQUENCE = (
    Phase.CONNECT,
    Phase.PREFLIGHT,
    Phase.CONFIGURE,
    Phase.LAUNCH,
    Phase.STAGING,
    Phase.STAGED,
    Phase.FORMATION,
    Phase.FINISH,
)


def advance(current: Phase, new: Phase) -> Phase:
    """``new`` if the table lets ``current`` go there; raises
    :class:`~swarmgcs.errors.IllegalTransition` (naming both) otherwise."""
    return IllegalTransition.check(TRANSITIONS, "flight phase", current, new)
