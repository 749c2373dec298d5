"""Event-triggered transmission: trigger, drift tolerance, keep-alive; periodic sends every tick."""

from dataclasses import replace

import numpy as np
from numpy.testing import assert_allclose

from swarmgcs.core.transmission import lead_command, transmission_init, transmission_step


def test_first_tick_sends_then_holds(mission):
    # tolerance 0.6 m/s², keep-alive 0.4 s; the deficit rule is tested on its own below
    cfg = replace(mission.transmission, deficit_tolerance_mps=0.0)
    st = transmission_init((2,))
    cmd = np.array([[1.0, 0, 0], [0, 0, 0]])
    st, sent = transmission_step(st, cmd, np.zeros(2, bool), 0.0, cfg)
    assert sent.tolist() == [True, True]  # nothing held yet: deadline already passed
    st, sent = transmission_step(st, cmd + [[0.5, 0, 0], [0, 0.59, 0]], np.zeros(2, bool), 0.02, cfg)
    assert sent.tolist() == [False, False]  # within tolerance
    assert_allclose(st.held_mps2, cmd)  # the vehicles still hold the old setpoints


def test_drift_and_trigger_send(mission):
    cfg = replace(mission.transmission, deficit_tolerance_mps=0.0)
    st = transmission_init((3,))
    st, _ = transmission_step(st, np.zeros((3, 3)), np.zeros(3, bool), 0.0, cfg)
    cmd = np.array([[0.61, 0, 0], [0.1, 0, 0], [0.1, 0, 0]])
    st, sent = transmission_step(st, cmd, np.array([False, True, False]), 0.02, cfg)
    assert sent.tolist() == [True, True, False]
    assert_allclose(st.held_mps2[2], 0.0)


def test_keepalive_deadline(mission):
    cfg = mission.transmission
    st = transmission_init((1,))
    st, _ = transmission_step(st, np.zeros((1, 3)), np.zeros(1, bool), 0.0, cfg)
    times = []
    for k in range(1, 101):
        st, sent = transmission_step(st, np.zeros((1, 3)), np.zeros(1, bool), k * 0.02, cfg)
        if sent[0]:
            times.append(k * 0.02)
    # a still formation: one keep-alive every 0.4 s (PX4 needs > 2 Hz), never a gap above it
    assert_allclose(np.diff([0.0] + times), 0.4, atol=1e-9)
    # a strategy can impose its own (e.g. a shorter bound for a stale-command budget)
    st2 = transmission_init((1,))
    st2, _ = transmission_step(st2, np.zeros((1, 3)), np.zeros(1, bool), 0.0, cfg)
    st2, sent = transmission_step(st2, np.zeros((1, 3)), np.zeros(1, bool), 0.2, cfg, keepalive_s=0.2)
    assert sent[0]


def test_periodic_sends_every_tick(mission):
    cfg = replace(mission.transmission, policy="periodic")
    st = transmission_init((4,))
    for k in range(5):
        st, sent = transmission_step(st, np.zeros((4, 3)), np.zeros(4, bool), k * 0.02, cfg)
        assert sent.all()


def test_urgent_sends(mission):
    st = transmission_init((2,))
    st, _ = transmission_step(st, np.zeros((2, 3)), np.zeros(2, bool), 0.0, mission.transmission)
    st, sent = transmission_step(
        st, np.zeros((2, 3)), np.zeros(2, bool), 0.02, mission.transmission, urgent=np.array([True, False])
    )
    assert sent.tolist() == [True, False]


def test_deficit_sends_a_persistent_small_offset_not_a_blip(mission):
    """The held setpoint's cost ∫(command − held) dt: a small persistent offset below the command
    tolerance goes out once it has cost the configured velocity; a one-tick blip does not."""
    cfg = replace(mission.transmission, command_tolerance_mps2=0.6, deficit_tolerance_mps=0.045, keepalive_s=10.0)
    st = transmission_init((2,))
    st, _ = transmission_step(st, np.zeros((2, 3)), np.zeros(2, bool), 0.0, cfg)
    sent_at = {0: [], 1: []}
    for k in range(1, 11):
        cmd = np.zeros((2, 3))
        cmd[0, 0] = 0.5  # vehicle 0: a persistent 0.5 m/s² the vehicle does not hold
        if k == 1:
            cmd[1, 1] = 0.5  # vehicle 1: one tick of it, then back to what it holds
        st, sent = transmission_step(st, cmd, np.zeros(2, bool), k * 0.02, cfg)
        for i in (0, 1):
            if sent[i]:
                sent_at[i].append(k)
    # 0.5 m/s² × 0.02 s = 0.01 m/s a tick: past 0.045 m/s at the fifth tick, then held, no resend
    assert sent_at[0] == [5]
    assert_allclose(st.held_mps2[0], [0.5, 0.0, 0.0])
    assert_allclose(st.deficit_mps[0], 0.0)
    assert sent_at[1] == []  # 0.01 m/s lost once: below the tolerance, nothing to send
    assert_allclose(st.deficit_mps[1], [0.0, 0.01, 0.0], atol=1e-12)


def test_deficit_off_by_default_keeps_the_old_rule(mission):
    cfg = replace(mission.transmission, deficit_tolerance_mps=0.0, keepalive_s=10.0)
    st = transmission_init((1,))
    st, _ = transmission_step(st, np.zeros((1, 3)), np.zeros(1, bool), 0.0, cfg)
    for k in range(1, 50):
        st, sent = transmission_step(st, np.full((1, 3), 0.3), np.zeros(1, bool), k * 0.02, cfg)
        assert not sent[0]  # ‖(0.3, 0.3, 0.3)‖ = 0.52 < 0.6: only the command tolerance applies


def test_lead_extrapolates_the_trend_and_skips_impulses():
    """The value sent leads the command along its trend: a ramp of 1 m/s² per second sent with
    a 0.1 s lead is 0.1 m/s² ahead; an impulse goes out as it is and leaves the trend alone, so
    the tick after it extrapolates from the last continuous command, not from the impulse."""
    st = transmission_init((2,))
    no = np.zeros(2, bool)
    st, val = lead_command(st, np.zeros((2, 3)), no, 0.0, 0.1, 0.0, 10.0)
    assert_allclose(val, 0.0)  # no trend yet: sent as it is
    ramp = np.array([[0.02, 0.0, 0.0], [0.0, 0.0, 0.02]])  # 1 m/s² per second for 0.02 s
    st, val = lead_command(st, ramp, no, 0.02, 0.1, 0.0, 10.0)
    assert_allclose(val, ramp + [[0.1, 0, 0], [0, 0, 0.1]])
    impulse = np.array([[5.0, 0.0, 0.0], [0.0, 0.0, 0.04]])
    st, val = lead_command(st, impulse, np.array([True, False]), 0.04, 0.1, 0.0, 10.0)
    assert_allclose(val[0], [5.0, 0.0, 0.0])  # the impulse as the law gave it
    assert_allclose(val[1], [0.0, 0.0, 0.14])  # the other vehicle's ramp goes on
    st, val = lead_command(st, np.array([[0.06, 0.0, 0.0], [0.0, 0.0, 0.06]]), no, 0.06, 0.1, 0.0, 10.0)
    # vehicle 0's trend spans the impulse: (0.06 − 0.02)/(0.06 − 0.02) = 1 m/s² per second
    assert_allclose(val, [[0.16, 0, 0], [0, 0, 0.16]], atol=1e-12)


def test_an_impulse_on_the_first_tick_does_not_seed_the_trend():
    """Form-up starts with impulses (the followers are far from their slots): the tick after one
    sends the continuous command as it is, not extrapolated from the impulse back down."""
    st = transmission_init((2,))
    impulse = np.array([[6.5, 0.0, 0.0], [6.5, 0.0, 0.0]])
    st, val = lead_command(st, impulse, np.array([True, False]), 0.0, 0.1, 0.0, 10.0)
    assert_allclose(val, impulse)
    u = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    st, val = lead_command(st, u, np.zeros(2, bool), 0.02, 0.1, 0.0, 10.0)
    assert_allclose(val[0], [1.0, 0.0, 0.0])  # no trend yet: as it is, no counter-pulse
    assert_allclose(val[1], [-10.0, 0.0, 0.0])  # a continuous 6.5 → 1 drop, led (1 − 27.5), saturated
    st, val = lead_command(st, u + [[0.02, 0, 0], [0.02, 0, 0]], np.zeros(2, bool), 0.04, 0.1, 0.0, 10.0)
    assert_allclose(val[0], [1.02 + 0.1, 0.0, 0.0])  # seeded at the last tick: led from now on
    assert st.trend_ok is None


def test_lead_trend_is_low_passed():
    """With a filter time constant the trend follows a step in the command's rate gradually:
    a ramp that starts at once is extrapolated by dt/(T + dt) of its rate on the first tick."""
    st = transmission_init((1,))
    no = np.zeros(1, bool)
    st, _ = lead_command(st, np.zeros((1, 3)), no, 0.0, 0.1, 0.06, 10.0)
    st, val = lead_command(st, np.array([[0.02, 0.0, 0.0]]), no, 0.02, 0.1, 0.06, 10.0)
    assert_allclose(val, [[0.02 + 0.1 * 0.25, 0, 0]])  # rate 1 m/s³ seen as 0.02/(0.06 + 0.02) of it
    for k in range(2, 40):
        st, val = lead_command(st, np.array([[0.02 * k, 0.0, 0.0]]), no, 0.02 * k, 0.1, 0.06, 10.0)
    assert_allclose(val[0, 0], 0.02 * 39 + 0.1, rtol=1e-4)  # settled on the ramp's rate


def test_lead_saturates_at_a_max():
    st = transmission_init((1,))
    st, _ = lead_command(st, np.zeros((1, 3)), np.zeros(1, bool), 0.0, 0.1, 0.0, 10.0)
    st, val = lead_command(st, np.array([[9.0, 0.0, 0.0]]), np.zeros(1, bool), 0.02, 0.1, 0.0, 10.0)
    assert_allclose(val, [[10.0, 0.0, 0.0]])  # 9 + 0.1·450 = 54 m/s², cut to a_max


def test_lead_improves_the_event_policys_tracking(mission):
    """The reason for the lead, measured on seed 42 (the issue's seed). On the ideal plant it
    narrowed the event policy's gap to periodic (1.124× → 1.081×, session 3); on the PX4 SIH plant
    with the observer (issue 11) the gap is ~3 % either way, and the lead lowers the event
    policy's p50 (0.247 → 0.236 m) for +10 % setpoints (7.27 → 8.00 Hz)."""
    from .conftest import simulated

    p50, rate = {}, {}
    for lead in (0.0, mission.transmission.lead_s):
        m = replace(mission, transmission=replace(mission.transmission, lead_s=lead))
        ev = simulated(m, 42, "event", plant="px4_sih").metrics  # the mission's lead: the shared flight
        p50[lead], rate[lead] = ev["formation_error_p50_m"], ev["setpoint_rate_hz"]
    lead = mission.transmission.lead_s
    assert lead > 0.0
    assert p50[lead] < p50[0.0] - 0.005
    assert rate[lead] < rate[0.0] * 1.12
