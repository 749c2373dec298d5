"""Event-triggered setpoint transmission (issue 2 §5; the article's communication saving).

The vehicle holds the last acceleration setpoint it was sent (as PX4 offboard and ArduPilot
GUIDED do). Each tick and per vehicle, the policy decides whether a new setpoint goes out:

- ``event``: on an AETIPC trigger, when the command has moved more than a tolerance from what the
  vehicle holds, when the velocity the held setpoint has cost since it was sent (the running
  integral of command − held) exceeds a tolerance, when the caller marks it urgent, or when the
  autopilot's keep-alive deadline is near;
- ``periodic``: every tick (the article's comparison).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.mission.schema import TransmissionConfig

Array = NDArray[np.float64]


class TransmissionState(NamedTuple):
    """What each vehicle holds: ``held`` ``(..., N, 3)`` m/s², and when it was sent ``(..., N)`` s;
    ``deficit`` ``(..., N, 3)`` m/s: ``Σ (command − held)·Δt`` since it was sent, the velocity the
    vehicle has lost (or gained) by holding it; ``t_step_s``: the last tick's time."""

    held_mps2: Array
    t_sent_s: Array
    deficit_mps: Array
    t_step_s: float


def transmission_init(shape: tuple[int, ...]) -> TransmissionState:
    """Nothing sent yet: the vehicle holds zero acceleration (hover), and the first tick sends."""
    return TransmissionState(np.zeros(shape + (3,)), np.full(shape, -np.inf), np.zeros(shape + (3,)), -np.inf)


def transmission_step(
    state: TransmissionState,
    command_mps2: Array,
    fired: NDArray[np.bool_],
    t_s: float,
    cfg: TransmissionConfig,
    keepalive_s: float | None = None,
    urgent: NDArray[np.bool_] | None = None,
) -> tuple[TransmissionState, NDArray[np.bool_]]:
    """Decide which vehicles get ``command_mps2`` this tick; returns ``(new_state, sent (..., N))``.

    ``keepalive_s`` overrides the mission's (each autopilot strategy has its own deadline).
    """
    deficit = state.deficit_mps  # stays zero unless the deficit rule is in use
    if cfg.policy == "periodic":
        send = np.ones(fired.shape, dtype=bool)
    else:
        keep = cfg.keepalive_s if keepalive_s is None else keepalive_s
        diff = command_mps2 - state.held_mps2
        drift = np.einsum("...i,...i->...", diff, diff) > cfg.command_tolerance_mps2**2
        stale = (t_s - state.t_sent_s) >= keep - 1e-9
        send = fired | drift | stale
        use_deficit = cfg.deficit_tolerance_mps > 0.0
        if use_deficit:
            dt = t_s - state.t_step_s if state.t_step_s > -np.inf else 0.0
            deficit = deficit + diff * dt
            send |= np.einsum("...i,...i->...", deficit, deficit) > cfg.deficit_tolerance_mps**2
        if urgent is not None:
            send = send | urgent
        if use_deficit:  # whatever sent, the vehicle now holds the command: nothing owed
            deficit = np.where(send[..., None], 0.0, deficit)
    held = np.where(send[..., None], command_mps2, state.held_mps2)
    return TransmissionState(held, np.where(send, t_s, state.t_sent_s), deficit, t_s), send
