"""The flight phases and the request states as transition tables (issue 14): the legal sequences
walk through, anything else raises naming both states, and the runner turns an illegal phase
change into the safe stop."""

from __future__ import annotations

import pytest

from swarmgcs.errors import IllegalTransition
from swarmgcs.flight.agent import AgentRunner
from swarmgcs.flight.phases import AGENT_SEQUENCE, GROUND_STATION_SEQUENCE, TRANSITIONS, Phase, advance
from swarmgcs.flight.runner import FlightRunner
from swarmgcs.mavlink.link import REQUEST_TRANSITIONS, Request, RequestState


def _walk(sequence: tuple[Phase, ...]) -> Phase:
    phase = Phase.IDLE
    for nxt in sequence:
        phase = advance(phase, nxt)
    return phase


@pytest.mark.parametrize("sequence", [GROUND_STATION_SEQUENCE, AGENT_SEQUENCE])
def test_the_mission_sequences_are_legal_and_every_phase_may_shut_down(sequence):
    assert _walk(sequence) is Phase.FINISH
    for phase in (Phase.IDLE, *sequence):
        assert advance(phase, Phase.SHUTDOWN) is Phase.SHUTDOWN


def test_the_phase_values_are_the_names_the_event_log_records():
    assert [p.value for p in GROUND_STATION_SEQUENCE] == [
        "connect",
        "preflight",
        "configure",
        "launch",
        "staging",
        "formation",
        "finish",
    ]
    assert "staged" in [p.value for p in AGENT_SEQUENCE]
    assert Phase.FORMATION == "formation"  # a StrEnum: comparisons with the recorded strings hold
    assert set(TRANSITIONS) == set(Phase)
    assert FlightRunner.SEQUENCE == GROUND_STATION_SEQUENCE and AgentRunner.SEQUENCE == AGENT_SEQUENCE


@pytest.mark.parametrize(
    ("current", "new"),
    [
        (Phase.FORMATION, Phase.CONNECT),  # backwards
        (Phase.CONNECT, Phase.LAUNCH),  # skipping the pre-flight checks and the configuration
        (Phase.IDLE, Phase.FORMATION),
        (Phase.FINISH, Phase.FORMATION),
        (Phase.STAGED, Phase.STAGING),
        (Phase.SHUTDOWN, Phase.LAUNCH),  # the shutdown is final
        (Phase.SHUTDOWN, Phase.SHUTDOWN),
        (Phase.CONNECT, Phase.CONNECT),
    ],
)
def test_an_illegal_phase_transition_raises_naming_both_phases(current, new):
    with pytest.raises(IllegalTransition) as info:
        advance(current, new)
    assert f"{current.value} -> {new.value}" in str(info.value)
    assert (info.value.from_state, info.value.to_state) == (current.value, new.value)


def test_the_runner_turns_an_illegal_phase_change_into_the_safe_stop(mission, world):
    """A phase body out of order (a bug) ends the flight through the shutdown, its error naming
    the transition, and the event log shows the shutdown phase."""
    events: list[tuple[str, float, dict]] = []
    runner = FlightRunner(
        mission, world, [f"mem:{i}" for i in range(len(mission.vehicles))], lambda k, t, **f: events.append((k, t, f))
    )

    def nothing():
        yield from ()

    runner.SEQUENCE = (Phase.CONNECT, Phase.FORMATION)
    runner._phase_bodies = lambda: {Phase.CONNECT: nothing, Phase.FORMATION: nothing}
    for k in range(10):
        runner.step(0.1 * k)
        if runner.done:
            break
    assert runner.done and runner.outcome is not None and runner.outcome.name == "FAILED"
    assert "illegal flight phase transition connect -> formation" in (runner.error or "")
    assert [f["phase"] for k, _, f in events if k == "phase"] == ["connect", "shutdown"]
    assert runner.phase is Phase.SHUTDOWN and runner.status().phase == "shutdown"


def test_a_request_finishes_once():
    req = Request("command", "ARM", 400, lambda attempt: None, 0.5, 3)
    assert req.state == "pending" and not req.done
    seen = []
    req.add_done_callback(seen.append)
    req.finish(RequestState.DONE, result=0)
    assert req.state == "done" and req.done and seen == [req]
    for again in (RequestState.FAILED, RequestState.DONE, RequestState.PENDING):
        with pytest.raises(IllegalTransition, match="request 'ARM' transition done -> "):
            req.finish(again)
    assert req.state is RequestState.DONE and seen == [req]  # unchanged, no second callback
    assert set(REQUEST_TRANSITIONS) == set(RequestState)
    assert not REQUEST_TRANSITIONS[RequestState.DONE] and not REQUEST_TRANSITIONS[RequestState.FAILED]
