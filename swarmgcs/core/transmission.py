"""Event-triggered setpoint transmission (issue 2 §5; the article's communication saving).

The vehicle holds the last acceleration setpoint it was sent (as PX4 offboard and ArduPilot
GUIDED do). Each tick and per vehicle, the policy decides whether a new setpoint goes out:

- ``event``: on an AETIPC trigger, when the command has moved more than a tolerance from what the
  vehicle holds, when the velocity the held setpoint has cost since it was sent (the running
  integral of command − held) exceeds a tolerance, when the caller marks it urgent, or when the
  autopilot's keep-alive deadline is near;
- ``periodic``: every tick (the article's comparison).

Whatever the policy, the value sent can lead the command (:func:`lead_command`): the vehicle
holds a setpoint until the next one arrives, so the value that serves it best is where the
command is heading, not where it was when it left.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import saturate
from swarmgcs.mission.schema import TransmissionConfig

Array = NDArray[np.float64]


class TransmissionState(NamedTuple):
    """What each vehicle holds: ``held`` ``(..., N, 3)`` m/s², and when it was sent ``(..., N)`` s;
    ``deficit`` ``(..., N, 3)`` m/s: ``Σ (command − held)·Δt`` since it was sent, the velocity the
    vehicle has lost (or gained) by holding it; ``t_step_s``: the last tick's time; ``trend_mps2``
    ``(..., N, 3)`` and ``trend_t_s`` ``(..., N)``: the last continuous (non-impulse) command and
    its time, ``trend_rate_mps3`` its filtered rate of change, and ``trend_ok`` ``(..., N)`` which
    vehicles have had a continuous command yet (``None``: all of them; see :func:`lead_command`)."""

    held_mps2: Array
    t_sent_s: Array
    deficit_mps: Array
    t_step_s: float
    trend_mps2: Array | None = None
    trend_t_s: Array | None = None
    trend_rate_mps3: Array | None = None
    trend_ok: NDArray[np.bool_] | None = None


def transmission_init(shape: tuple[int, ...]) -> TransmissionState:
    """Nothing sent yet: the vehicle holds zero acceleration (hover), and the first tick sends."""
    return TransmissionState(np.zeros(shape + (3,)), np.full(shape, -np.inf), np.zeros(shape + (3,)), -np.inf)


def lead_command(
    state: TransmissionState,
    command_mps2: Array,
    fired: NDArray[np.bool_],
    t_s: float,
    lead_s: float,
    filter_s: float,
    a_max_mps2: float,
) -> tuple[TransmissionState, Array]:
    """The value to send: the command ``lead_s`` ahead along its trend (a departure, see below).

    ``u + lead_s·r``, saturated at ``a_max``, where ``r`` is the command's rate of change
    ``(u − u_last)/(t − t_last)`` through a first-order low-pass of time constant ``filter_s``
    and ``u_last`` the vehicle's last continuous command: an impulse (§2.3.7, ``fired``) is sent
    as it is and leaves the trend alone, so neither it nor the return from it is extrapolated.
    A vehicle's first continuous command has no trend and is sent as it is (an impulse on the
    first tick does not seed one). Returns ``(state with the new trend, value (..., N, 3))``.

    Not in the article. A vehicle holds its setpoint until the next arrives (issue 2 §5), which
    delays the command by half the hold on average; extrapolating the command by about that
    much puts the held value nearer the middle of the hold. Both policies use it, so ``--policy
    periodic`` stays the like-for-like comparison. The low-pass keeps telemetry jitter in live
    flight from being extrapolated (docs/decisions.md, "Command lead").
    """
    any_fired = bool(np.count_nonzero(fired))
    ok = state.trend_ok
    trend_t_s, trend_rate = state.trend_t_s, state.trend_rate_mps3  # set together with trend_mps2
    if (
        state.trend_mps2 is None or trend_t_s is None or trend_rate is None
    ):  # the first tick: no trend yet; an impulse does not seed one
        value, rate = command_mps2, np.zeros(command_mps2.shape)
        ok = ~fired if any_fired else None
    else:
        # A first-order low-pass of the rate, r ← r + (Δu − dt·r)/(T + dt) (the backward-Euler
        # "dirty derivative"); with T > 0 it stays finite even for a repeated tick time.
        dt = np.asarray(t_s - trend_t_s)[..., None]
        rate = trend_rate + (command_mps2 - state.trend_mps2 - dt * trend_rate) / np.maximum(filter_s + dt, 1e-9)
        value = saturate(command_mps2 + lead_s * rate, a_max_mps2)
        if ok is not None:  # vehicles with no continuous command yet: sent as is, seeded now
            seeded = ok[..., None]
            value = np.where(seeded, value, command_mps2)
            rate = np.where(seeded, rate, 0.0)
            ok = ok | ~fired
            ok = None if bool(ok.all()) else ok
    if any_fired:
        value = np.where(fired[..., None], command_mps2, value)
    if any_fired and state.trend_mps2 is not None and trend_t_s is not None and trend_rate is not None:
        keep = fired[..., None]
        trend, trend_t = np.where(keep, state.trend_mps2, command_mps2), np.where(fired, trend_t_s, t_s)
        rate = np.where(keep, trend_rate, rate)
    else:
        trend, trend_t = command_mps2, np.full(fired.shape, t_s)
    return state._replace(trend_mps2=trend, trend_t_s=trend_t, trend_rate_mps3=rate, trend_ok=ok), value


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
    return state._replace(
        held_mps2=held, t_sent_s=np.where(send, t_s, state.t_sent_s), deficit_mps=deficit, t_step_s=t_s
    ), send
