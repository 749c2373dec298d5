"""The flight session's one stop path (issue 14), in memory: a fake runner, no transports.

Whatever ends the flight (the runner's own outcome, SIGTERM, an exception, a cancellation) the
runner's safe stop is stepped to its end before :meth:`FlightSession.run` returns or re-raises,
and the ``end`` event is the last thing recorded. A driver decides how time advances.
"""

from __future__ import annotations

import asyncio
import os
import signal
from types import SimpleNamespace

import numpy as np
import pytest

from swarmgcs.flight.outcome import Outcome
from swarmgcs.runtime.session import FlightSession, RealTimeDriver

PERIOD_S = 0.001


class FakeRunner:
    """Flies until interrupted (or for ``finish_after`` steps), then a safe stop of
    ``stop_steps`` steps; counts the steps of each."""

    def __init__(self, finish_after: int | None = None, stop_steps: int = 3) -> None:
        self.links: list = []
        #: no ports, no vehicles: what the session reads of the runner's link plan (issue 15)
        self.router = SimpleNamespace(plan=SimpleNamespace(urls=()), ignored={}, elsewhere=0)
        self.mission = SimpleNamespace(vehicles=())
        self.done = False
        self.outcome: Outcome | None = None
        self.error: str | None = None
        self.setpoints_sent = np.zeros(0, dtype=np.int64)
        self.ticks = 0
        self.tick_inputs_s: list[float] = []
        self.finish_after = finish_after
        self.stop_steps = stop_steps
        self.flight_steps = 0
        self.safe_stop_steps = 0
        self._interrupt: tuple[Outcome, str | None] | None = None
        self._stopping = False
        self.signing = None  # unsigned (issue 15): the session logs packets as they are

    def set_wall_time(self, unix_s: float) -> None:
        pass

    def interrupt(self, outcome: Outcome = Outcome.INTERRUPTED, reason: str | None = None) -> None:
        if self._interrupt is None:
            self._interrupt = (outcome, reason)

    def step(self, now_s: float) -> None:
        if self.done:
            return
        if not self._stopping:
            self.flight_steps += 1
            if self._interrupt is not None:
                self.outcome, self.error = self._interrupt[0], self._interrupt[1] or "stopped"
                self._stopping = True
            elif self.finish_after is not None and self.flight_steps >= self.finish_after:
                self.outcome, self._stopping = Outcome.COMPLETED, True
            return
        self.safe_stop_steps += 1
        self.done = self.safe_stop_steps >= self.stop_steps

    def take_outgoing(self) -> list:
        return []

    def take_outgoing_routed(self) -> list:
        return []

    def status(self) -> None:
        return None


class FakeRecorder:
    def __init__(self) -> None:
        self.events: list[tuple[str, dict]] = []

    def event(self, kind: str, t_s: float, **fields) -> None:
        self.events.append((kind, fields))

    def record_mavlink(self, vehicle_id: int, raw: bytes, t_unix_s: float) -> None:
        pass

    def kinds(self) -> list[str]:
        return [k for k, _ in self.events]


class WallClock:
    def __init__(self) -> None:
        self.loop = asyncio.get_running_loop()

    def now_s(self) -> float:
        return self.loop.time()

    def observe(self, vehicle: int, time_boot_s: float) -> None:
        pass

    def wall_s(self, mission_s: float) -> float:
        return mission_s


def _session(runner: FakeRunner, recorder: FakeRecorder, **kw) -> FlightSession:
    return FlightSession(runner, WallClock(), recorder, [], quiet=True, **kw)  # type: ignore[arg-type]


def test_the_runners_own_outcome_steps_its_shutdown_to_the_end():
    runner, rec = FakeRunner(finish_after=5), FakeRecorder()

    async def main() -> Outcome:
        return await _session(runner, rec).run(RealTimeDriver(PERIOD_S))

    assert asyncio.run(main()) is Outcome.COMPLETED
    assert runner.done and runner.safe_stop_steps == 3
    assert rec.kinds()[-1] == "end" and rec.events[-1][1]["outcome"] == "COMPLETED"


def test_sigterm_interrupts_the_runner_and_its_safe_stop_runs():
    runner, rec = FakeRunner(), FakeRecorder()

    async def main() -> Outcome:
        asyncio.get_running_loop().call_later(0.05, os.kill, os.getpid(), signal.SIGTERM)
        return await _session(runner, rec).run(RealTimeDriver(PERIOD_S))

    assert asyncio.run(main()) is Outcome.TERMINATED
    assert runner.done and runner.safe_stop_steps == 3 and runner.flight_steps > 1
    assert "signal" in rec.kinds() and rec.kinds()[-1] == "end"
    # the handlers are gone with the session: SIGTERM is the default again
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_cancellation_steps_the_safe_stop_then_reraises():
    runner, rec = FakeRunner(stop_steps=20), FakeRecorder()

    async def main() -> None:
        task = asyncio.ensure_future(_session(runner, rec).run(RealTimeDriver(PERIOD_S)))
        await asyncio.sleep(0.05)
        task.cancel()
        await asyncio.sleep(0)
        task.cancel()  # cancelled again during the safe stop: it still runs to its end
        await task

    with pytest.raises(asyncio.CancelledError):
        asyncio.run(main())
    assert runner.done and runner.safe_stop_steps == 20 and runner.outcome is Outcome.INTERRUPTED
    assert "fatal" in rec.kinds() and rec.kinds()[-1] == "end"


def test_an_exception_in_a_check_fails_the_flight_after_the_safe_stop():
    runner, rec = FakeRunner(), FakeRecorder()

    def check(session: FlightSession) -> None:
        if runner.flight_steps >= 3:
            raise RuntimeError("boom")

    async def main() -> Outcome:
        return await _session(runner, rec, check=check).run(RealTimeDriver(PERIOD_S))

    with pytest.raises(RuntimeError, match="boom"):
        asyncio.run(main())
    assert runner.done and runner.safe_stop_steps == 3 and runner.outcome is Outcome.FAILED
    assert rec.kinds()[-1] == "end"


def test_a_failing_step_interrupts_the_runner_and_the_flight_ends_failed():
    runner, rec = FakeRunner(), FakeRecorder()
    real_step = runner.step
    calls = {"n": 0}

    def flaky(now_s: float) -> None:
        calls["n"] += 1
        if calls["n"] == 3:
            raise ValueError("a bug in a step")
        real_step(now_s)

    runner.step = flaky

    async def main() -> Outcome:
        return await _session(runner, rec).run(RealTimeDriver(PERIOD_S))

    assert asyncio.run(main()) is Outcome.FAILED
    assert runner.done and "internal error" in (runner.error or "")


def test_a_driver_decides_how_time_advances():
    """A driver of its own (as a lock-step one would be): virtual time, advanced by the driver,
    stepping the runner at every advance; the session's stop path is the same."""

    class VirtualClock:
        def __init__(self) -> None:
            self.t = 0.0

        def now_s(self) -> float:
            return self.t

        def observe(self, vehicle: int, time_boot_s: float) -> None:
            pass

        def wall_s(self, mission_s: float) -> float:
            return mission_s

    class StepDriver:
        def __init__(self, clock: VirtualClock) -> None:
            self.clock = clock
            self.started = False
            self.advances = 0

        async def start(self, session: FlightSession) -> None:
            self.started = True

        def telemetry(self, session: FlightSession) -> None:
            pass

        async def advance(self, session: FlightSession) -> None:
            self.advances += 1
            self.clock.t += 0.02
            await asyncio.sleep(0)

    runner, rec, clock = FakeRunner(finish_after=10), FakeRecorder(), VirtualClock()
    driver = StepDriver(clock)

    async def main() -> Outcome:
        session = FlightSession(runner, clock, rec, [], quiet=True)
        return await session.run(driver)

    assert asyncio.run(main()) is Outcome.COMPLETED
    assert driver.started and driver.advances == runner.flight_steps + runner.safe_stop_steps
    assert clock.t == pytest.approx(0.02 * driver.advances)
