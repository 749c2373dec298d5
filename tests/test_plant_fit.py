"""The plant fit (issue 11): it recovers a known plant from synthetic data and from an emulator
flight's tlogs."""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from swarmgcs.core.dynamics import PlantModel, plant_drag, plant_init, plant_step, plant_thrust
from swarmgcs.core.plant_models import ARDUPILOT, PX4_SIH
from swarmgcs.sim.plant_fit import Series, fit_plant, load_tlog

EPOCH_S = 1.8e9  #: UNIX time the in-memory flights' tlogs start at


def _close(got: float, want: float, rel: float = 0.10, abs_: float = 0.0) -> bool:
    if math.isinf(want):
        return math.isinf(got)
    return abs(got - want) <= rel * abs(want) + abs_


def _assert_recovers(model: PlantModel, fitted: PlantModel, jerk: bool, what: str) -> None:
    for field in ("delay_s", "tau_s", "gain", "drag_per_s") + (("jerk_mps3",) if jerk else ()):
        for ax in (0, 2):
            want, got = getattr(model, field)[ax], getattr(fitted, field)[ax]
            assert _close(got, want), f"{what}: {field}[{'xz'[ax // 2]}] fitted {got}, plant {want}"


# -- (a) synthetic: plant_step under a sysid-like excitation -------------------------------------


def _sysid_flight(model: PlantModel, amps=(0.5, 1.0, 2.0), dt_s: float = 0.01, seed: int = 1) -> Series:
    """sysid's step runs through ``plant_step`` at the emulator's 100 Hz (the fit's grid: its lag
    is discretised as ``plant_step``'s and sysid's, which at a finer plant step reads ~half a grid
    step, 5 ms, more delay): per axis N, E, D and amplitude A, +A 2 s, −A 2 s, 0 4 s (D flown up
    first), streamed at 50 Hz; LOCAL_POSITION_NED sampled at 50 Hz with a
    millisecond time_boot_ms, received 2–7 ms later on a host clock 1000 s ahead. Between two
    stretches a second of velocity setpoints (type_mask 0x0FC7, not acceleration: the fit must
    skip them) while the plant gets zeros. Samples come shuffled, some twice."""
    rng = np.random.default_rng(seed)
    plan: list[tuple[float, np.ndarray, bool]] = [(2.0, np.zeros(3), True)]
    for ax in range(3):
        for a in amps:
            sign = -1.0 if ax == 2 else 1.0  # NED: up first
            for dur, s in ((2.0, 1.0), (2.0, -1.0), (4.0, 0.0)):
                u = np.zeros(3)
                u[ax] = sign * s * a
                plan.append((dur, u, True))
        plan.append((1.0, np.zeros(3), False))
    n_steps = int(round(sum(p[0] for p in plan) / dt_s))
    state = plant_init(np.zeros((1, 3)), np.zeros((1, 3)), model, dt_s)
    edges = np.cumsum([0.0] + [p[0] for p in plan])
    sp_t, sp_a, sp_ok, lp_t, lp_b, lp_p, lp_v = [], [], [], [], [], [], []
    sp_every, lp_every = int(round(0.02 / dt_s)), int(round(0.02 / dt_s))
    u_held = np.zeros(3)
    for k in range(n_steps):
        t = k * dt_s
        seg = min(int(np.searchsorted(edges, t + 1e-9, side="right")) - 1, len(plan) - 1)
        if k % sp_every == 0:
            _, u, ok = plan[seg]
            sp_t.append(1000.0 + t + rng.uniform(0.0, 0.001))
            sp_a.append(u)
            sp_ok.append(ok)
            u_held = u if ok else np.zeros(3)
        if k % lp_every == 0:
            ned = lambda x: np.array([x[0, 0], x[0, 1], -x[0, 2]])  # noqa: E731 - mission (z up) -> NED
            lp_t.append(1000.0 + t + rng.uniform(0.002, 0.007))
            lp_b.append(math.floor(t * 1000.0) / 1000.0)
            lp_p.append(ned(state.p))
            lp_v.append(ned(state.v) + rng.normal(0.0, 0.002, 3))
        u_mission = np.array([[u_held[0], u_held[1], -u_held[2]]])
        state, _ = plant_step(state, model, u_mission, dt_s)
    order = rng.permutation(len(lp_t))
    order = np.concatenate([order, order[:50]])  # unsorted, duplicated
    arr = lambda x: np.asarray(x, float)  # noqa: E731
    return Series(
        arr(sp_t),
        arr(sp_a),
        arr(lp_t)[order],
        arr(lp_p)[order],
        arr(lp_v)[order],
        arr(lp_b)[order],
        np.asarray(sp_ok),
        None,
        "synthetic",
    )


@pytest.mark.parametrize("model, jerk", [(PX4_SIH, False), (ARDUPILOT, True)], ids=["px4_sih", "ardupilot"])
def test_fit_recovers_plant_step_parameters_from_sysid_steps(model, jerk):
    # no tilt limit: sysid's small steps stay far below it, and the fit has no limit to find
    model = replace(model, tilt_max_deg=90.0, a_up_max_mps2=math.inf)
    if any(w > 0 for w in model.wn_rad_s):
        # the fit's model class is sysid's (first-order lag, a fixed rate limit): ArduPilot's
        # vertical loop (second order, overspeed jerk gain; plant_models._AP_VERTICAL) is checked
        # against the recordings by the replay tests, so here its axis is put in that class
        model = replace(
            model,
            wn_rad_s=(0.0, 0.0, 0.0),
            zeta=(1.0, 1.0, 1.0),
            jerk_overspeed_up_mps=math.inf,
            jerk_overspeed_down_mps=math.inf,
            delay_s=(model.delay_s[0], model.delay_s[1], 0.08),
            tau_s=(model.tau_s[0], model.tau_s[1], 0.22),
        )
    fit = fit_plant(_sysid_flight(model), name="refit")
    m = fit.model
    _assert_recovers(model, m, jerk, model.name)
    if not jerk:
        assert math.isinf(m.jerk_mps3[0]) and math.isinf(m.jerk_mps3[2])
    assert m.bias_mps2[2] == pytest.approx(model.bias_mps2[2], abs=0.005)
    if model.drag_quad_per_m[0] > 0:
        assert _close(m.drag_quad_per_m[0], model.drag_quad_per_m[0], rel=0.15)
    assert min(fit.horizontal.r2.values()) > 0.99 and fit.vertical.r2["D"] > 0.99


# -- (b) the Done-when: the emulator's own plant from an emulator flight's tlog --------------------


def _emulator_plant(flight, i: int) -> PlantModel:
    """The plant the emulator flies for vehicle ``i``: ``Fleet.plant_model(i)`` (the emulator
    flying :func:`plant_step`, issue 11's emulator half)."""
    return flight.sim.fleet.plant_model(i)


def _stand_in_plant(monkeypatch, model: PlantModel) -> None:
    """Until ``Fleet`` flies :func:`plant_step` itself (``Fleet.plant_model`` missing): make its
    point mass fly ``model`` by feeding it the plant's thrust minus drag as the command (same
    delay line, rate limit, lag, gain, bias and drag; the point mass adds its a_max/v_max)."""
    from sitl_bridge.vehicle import Fleet

    original = Fleet.step

    def step(self, dt_s):
        st = getattr(self, "_plant_state", None)
        if st is None:
            st = plant_init(self.p, self.v, model, dt_s)
        st, thrust = plant_thrust(st._replace(p=self.p, v=self.v), model, self.a_cmd, dt_s)
        self._plant_state = st
        cmd, self.a_cmd = self.a_cmd, thrust - plant_drag(model, self.v)
        try:
            return original(self, dt_s)
        finally:
            self.a_cmd = cmd

    monkeypatch.setattr(Fleet, "step", step)
    monkeypatch.setattr(Fleet, "plant_model", lambda self, i: model, raising=False)


def _recorded_flight(mission, personality: str, folder: Path):
    """``InMemoryFlight`` whose every frame sent or received goes into ``vehicleN.tlog`` through
    :class:`RunRecorder`, as the live runtime writes them (``runtime/app.py``). With
    ``script`` set (a function of mission time → NED acceleration or None), the runner's own
    setpoints are dropped and the script's are sent instead, at 50 Hz, type_mask 0x0C3F, to every
    vehicle (the runner keeps its heartbeats and everything else)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as mavlink2

    from swarmgcs.runtime.recorder import RunRecorder
    from tests.gcs.harness import InMemoryFlight

    class RecordedFlight(InMemoryFlight):
        def __init__(self) -> None:
            super().__init__(mission, seed=42, personality=personality)
            self.rec = RunRecorder(folder, [i + 1 for i in range(len(mission.vehicles))])
            self.script = None
            self._next_sp = 0.0
            self._gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

        def _recv_down(self, out) -> None:
            for i, link, data in out:
                if link == 0:
                    for msg in self.runner.receive(i, data, self.sim.now_s, datagram=True):
                        self.rec.record_mavlink(i + 1, bytes(msg.get_msgbuf()), EPOCH_S + self.sim.now_s)

        def _send(self, i: int, data: bytes) -> None:
            self.rec.record_mavlink(i + 1, data, EPOCH_S + self.sim.now_s)
            self._recv_down(self.sim.receive(i, data, 0))

        def step(self) -> None:
            self._recv_down(self.sim.step())
            self.runner.step(self.sim.now_s)
            for i, data in self.runner.take_outgoing():
                if self.script is not None and data[7:10] == bytes((84, 0, 0)):
                    continue  # the runner's SET_POSITION_TARGET_LOCAL_NED (MAVLink 2 id 84)
                self._send(i, data)
            if self.script is not None and self.sim.now_s >= self._next_sp - 1e-9:
                self._next_sp = self.sim.now_s + 0.02
                a = self.script(self.sim.now_s)
                for i in range(len(mission.vehicles)):
                    msg = mavlink2.MAVLink_set_position_target_local_ned_message(
                        0, i + 1, 1, 1, 0x0C3F, 0, 0, 0, 0, 0, 0, a[0], a[1], a[2], 0, 0
                    )
                    self._send(i, bytes(msg.pack(self._gcs)))

    return RecordedFlight()


def _steps_script(t0: float, amp: float = 1.0):
    """sysid's step profile on N, E, then D (up first): +A 2 s, −A 2 s, 0 4 s each, from ``t0``."""

    def script(t: float):
        k, r = divmod(t - t0, 8.0)
        a = [0.0, 0.0, 0.0]
        if 0 <= k < 3:
            s = 1.0 if r < 2.0 else -1.0 if r < 4.0 else 0.0
            a[int(k)] = -s * amp if k == 2 else s * amp
        return a

    return script


@pytest.mark.slow
def test_fit_recovers_the_emulators_plant_from_its_flights_tlogs(mission, monkeypatch):
    """The tunnel mission (no obstacles) flown by the ground station against the emulator (PX4
    personality) until the formation phase; then 24 s of sysid's steps (±1 m/s² on N, E, D)
    sent through the emulator's MAVLink interface in place of the runner's setpoints; two
    vehicles' tlogs fitted jointly, the whole flight (formation and steps).

    Why a scripted excitation: the formation's own setpoints alone are smooth (no steps), so
    delay and lag trade against each other and the fit lands one 10 ms grid step off in delay
    (0.12 / 0.03 s for 0.13 / 0.04 s), which is more than 10 % of the vertical 0.04 s."""
    from sitl_bridge.vehicle import Fleet

    if not hasattr(Fleet, "plant_model"):  # before the emulator flies plant_step: a stand-in
        _stand_in_plant(monkeypatch, PX4_SIH)
    clear = replace(mission, obstacles=replace(mission.obstacles, bands=()))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        f = _recorded_flight(clear, "px4", folder)
        f.run(60.0, until=lambda fl: "formation" in fl.phases())
        assert "formation" in f.phases()
        f.run(2.0)
        f.script = _steps_script(f.now_s + 1.0)
        f.run(26.0)
        f.rec.close()
        fit = fit_plant([load_tlog(str(folder / f"vehicle{i}.tlog")) for i in (1, 2)], name="emulator")
    want = _emulator_plant(f, 0)
    _assert_recovers(want, fit.model, jerk=False, what="emulator flight")
    assert math.isinf(fit.model.jerk_mps3[0]) == math.isinf(want.jerk_mps3[0])
    # the bias is an intercept per step window here, not a hover's (poorly conditioned: see the
    # decisions, "Fitting a plant"): measured −0.039 against −0.019 m/s² after the merge of the
    # observer and the second-order ArduPilot vertical; PX4's hover noise is σ 0.26 m/s² vertically
    assert fit.model.bias_mps2[2] == pytest.approx(want.bias_mps2[2], abs=0.03)


# -- (c) the real-SITL recordings: sysid's own fit, reproduced -------------------------------------

REAL_SITL = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "real-sitl"
#: ArduPilot's velocity loop cancels the drag (sysid: 0.035–0.046 /s): 5 % of that is 0.002 /s,
#: below what the steps determine (0.008 /s is 0.03 m/s² at the steps' 4 m/s, under half the
#: 0.07 m/s² RMSE; sysid's own windows with setpoints held from grid-step midpoints already move
#: it 7 %). Drag agrees within 5 % or this, whichever is larger.
DRAG_ABS_PER_S = 0.01


def _check_against_sysid(folder_name: str) -> None:
    """The folder's default selection (open-loop steps ≤ 2 m/s², each on its own axis: sysid's
    ``amp_le_2`` runs), fitted with sysid's model (linear drag), agrees with ``summary.json``'s
    ``axis_fit.<axis>.amp_le_2`` per axis: delay within 0.01 s, τ within 0.02 s, gain and drag
    within 5 % (drag: or 0.01 /s, see :data:`DRAG_ABS_PER_S`), rate limit within 25 %."""
    import json

    from swarmgcs.sim.plant_fit import load_recording

    folder = REAL_SITL / folder_name
    if not (folder / "summary.json").exists() or not (folder / "raw").is_dir():
        pytest.fail(
            f"real-SITL recording missing: {folder} (summary.json and raw/ are needed; the shared "
            "reference data lives beside the worktree in shared/reference/real-sitl)"
        )
    want = json.loads((folder / "summary.json").read_text())["axis_fit"]
    series = load_recording(str(folder))
    fit = fit_plant(series, allow_quad=False)
    got = {"N": fit.horizontal.per_axis["N"], "E": fit.horizontal.per_axis["E"], "D": fit.vertical}
    bad = []
    for ax, f in got.items():
        w = want[ax]["amp_le_2"]
        jw = math.inf if w["jerk_mps3"] is None else w["jerk_mps3"]
        checks = [
            ("delay_s", f.delay_s, w["delay_s"], abs(f.delay_s - w["delay_s"]) <= 0.01 + 1e-9),
            ("tau_s", f.tau_s, w["tau_s"], abs(f.tau_s - w["tau_s"]) <= 0.02 + 1e-9),
            ("gain", f.gain, w["gain"], _close(f.gain, w["gain"], rel=0.05)),
            (
                "drag_per_s",
                f.drag_per_s,
                w["drag_per_s"],
                _close(f.drag_per_s, w["drag_per_s"], rel=0.05, abs_=DRAG_ABS_PER_S),
            ),
            ("jerk_mps3", f.jerk_mps3, jw, _close(f.jerk_mps3, jw, rel=0.25)),
        ]
        bad += [f"{ax} {name}: fitted {g:.4g}, sysid {s:.4g}" for name, g, s, ok in checks if not ok]
    assert not bad, f"{folder_name} ({series.selection}): " + "; ".join(bad)
    # the joint horizontal fit leans on the quieter axis and stays within the two axes' values
    h = fit.horizontal
    for name in ("gain", "drag_per_s"):
        lo, hi = sorted((getattr(got["N"], name), getattr(got["E"], name)))
        assert lo - 1e-9 <= getattr(h, name) <= hi + 1e-9, f"joint {name} {getattr(h, name)} outside N/E [{lo}, {hi}]"


def test_fit_of_px4_sih_steps_agrees_with_sysid():
    """PX4 SIH ran at 0.976× the wall clock (0.85× in places): vehicle time, the clock map and
    the step windows must all line up for the fit to agree."""
    _check_against_sysid("px4-sih-1.16")


@pytest.mark.slow
@pytest.mark.parametrize("folder", ["arducopter-4.7-dev", "arducopter-4.7-dev-guid-options-48"])
def test_fit_of_ardupilot_steps_agrees_with_sysid(folder):
    _check_against_sysid(folder)


def test_open_loop_share_tells_steps_from_a_closed_loop():
    from swarmgcs.sim.plant_fit import Window, open_loop_s

    t = np.arange(0.0, 10.0, 0.01)
    step = np.zeros((len(t), 3))
    step[(t >= 1.0) & (t < 3.0), 0] = 1.0
    step[(t >= 3.0) & (t < 5.0), 0] = -1.0  # then zeros: the step's return counts too
    loop = np.stack([0.3 * np.sin(2 * t), np.zeros_like(t), np.zeros_like(t)], 1)
    w = lambda u: Window("x", t, u, np.zeros_like(u), np.zeros_like(u), 0, len(t))  # noqa: E731
    assert open_loop_s(w(step)) == pytest.approx(9.0, abs=0.02)
    assert open_loop_s(w(loop)) == 0.0
    assert open_loop_s(w(np.zeros((len(t), 3)))) == 0.0
