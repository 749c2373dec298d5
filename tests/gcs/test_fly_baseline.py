"""`fly --method apf-astar` (issue 13 part 2): the ground station flies the APF-A* baseline
against the emulator, in memory (tests/gcs/harness.py), sending every vehicle a setpoint on every
control tick as the baseline does in ``sim``.

The cheapest flight that shows it: the tunnel's first 40 m (``short``) with three vehicles (the
leader and the two above and to the right of it; each vehicle is most of the emulator's cost),
flown from the ground through take-off and staging into 4 s of the formation phase."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from swarmgcs.mission import load_mission

from ..mission_text import short, write_variant
from .harness import InMemoryFlight

FORMATION_S = 4.0


def test_fly_flies_the_baseline_with_a_setpoint_every_control_tick(tmp_path):
    m = load_mission(write_variant(tmp_path, "short.yaml", short))
    m = replace(m, control=replace(m.control, method="apf_astar"), vehicles=tuple(v for v in m.vehicles if v.id <= 3))
    f = InMemoryFlight(m, seed=42)
    f.run(120, until=lambda fl: fl.runner.phase == "formation")
    assert f.runner.phase == "formation", f.runner.error
    start_s, sent_before = f.now_s, f.runner.setpoints_sent.copy()
    f.run(FORMATION_S)
    r = f.runner
    assert r.phase == "formation" and r.error is None and not any(ap.crashed for ap in f.sim.vehicles)
    # The control rate (50 Hz) for every vehicle: the baseline has no event trigger.
    rate = (r.setpoints_sent - sent_before) / (f.now_s - start_s)
    np.testing.assert_allclose(rate, m.control.rate_hz, rtol=0.03)
    assert not r.triggers.any()
    # It flies toward its goal: the leader is at least 3 m nearer it than when the phase began.
    tr = r.trajectory
    lead = m.leader_index
    goal = np.asarray(m.tunnel.end_m, dtype=float)
    d = np.linalg.norm(tr.p[[0, tr.length - 1], lead] - goal, axis=-1)
    assert tr.length >= FORMATION_S * m.control.rate_hz - 1 and d[1] < d[0] - 3.0
