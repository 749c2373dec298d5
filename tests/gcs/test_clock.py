"""The ground station's mission clock: wall × speedup, following a lock-stepped emulator."""

import pytest

from swarmgcs.runtime.app import MissionClock


class FakeLoop:
    def __init__(self):
        self.t = 100.0

    def time(self):
        return self.t


def test_real_time_clock_is_the_wall_clock():
    loop = FakeLoop()
    c = MissionClock(loop, 1.0)
    c.observe(0, 50.0)
    loop.t += 2.0
    assert c.now_s() == pytest.approx(2.0)  # at speedup 1 vehicles never hold it back


def test_speedup_clock_waits_for_a_stalled_emulator_then_runs_free():
    loop = FakeLoop()
    c = MissionClock(loop, 10.0)
    c.observe(0, 0.0)
    loop.t += 0.1  # 1 s of mission time by the wall...
    c.observe(0, 0.5)  # ...but the emulator only got 0.5 s done
    assert c.now_s() == pytest.approx(0.5 + MissionClock.LEAD_S)
    loop.t += 1.0  # emulator frozen for 1 s wall: still held, never backwards
    assert c.now_s() == pytest.approx(0.6)
    loop.t += 1.5  # frozen for 2.5 s wall: a dead swarm, the clock runs free to flag it
    assert c.now_s() == pytest.approx(26.0)
    c.observe(0, 0.7)  # the emulator resumes: the clock does not go back
    assert c.now_s() == pytest.approx(26.0)
