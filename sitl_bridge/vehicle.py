"""Physics of the whole swarm at once: the identified plant of each vehicle's autopilot
(issue 11), on the ground until takeoff, falling when its motors are off.

State lives in ``(N, 3)`` arrays in the mission frame (x along the tunnel, y left, z up; m, m/s,
m/s²). The integrator is :func:`swarmgcs.core.dynamics.plant_step` (delay, rate limit, lag,
gain, bias, tilt limit and drag of :class:`~swarmgcs.core.dynamics.PlantModel`; the article's
point mass is the model ``ideal``): this module adds only what the plant does not have (ground
contact, gravity with the motors off, estimate noise) and the choice of model per vehicle.
Vehicles may fly different models (an ArduPilot vehicle changes model when its GUID_OPTIONS
changes); they are stepped in one vectorised call per model in use, the whole fleet at once
when they all fly the same one.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarmgcs.core.dynamics import PlantModel, PlantState, plant_drag, plant_step
from swarmgcs.core.plant_models import FITTED, by_name

from .config import DynamicsConfig

Array = NDArray[np.float64]

#: Standard gravity (m/s²), what a vehicle with its motors off falls with.
GRAVITY_MPS2 = 9.80665

#: The fit of each personality before anything is configured (ArduPilot boots with
#: GUID_OPTIONS 0; :func:`personality_plant` picks the one for the current parameters).
DEFAULT_PLANT = {"px4": "px4_sih", "ardupilot": "ardupilot_guided"}


def personality_plant(personality: str, guid_options: int = 0) -> str:
    """The fitted plant of an autopilot: PX4 → ``px4_sih``; ArduPilot → ``ardupilot`` (the
    open-loop fit) when GUID_OPTIONS has bit 4 or 5 set, else ``ardupilot_guided``."""
    if personality == "px4":
        return "px4_sih"
    return "ardupilot" if int(guid_options) & 0b110000 else "ardupilot_guided"


class Fleet:
    """N vehicles stepped together at a fixed ``dt``, each through its own plant model.

    ``thrust[i]`` False (disarmed, crashed or failed) makes vehicle i fall freely if airborne
    and stay put on the ground. A landed vehicle leaves the ground only when its commanded
    vertical acceleration is upward (z > 0), as a multicopter needs thrust above hover.
    ``a_cmd`` is the setpoint each autopilot feeds its plant; ``a`` the acceleration the
    vehicle had over the last step.
    """

    def __init__(self, homes_m: Array, dyn: DynamicsConfig, personality: str = "px4") -> None:
        homes = np.asarray(homes_m, dtype=float).reshape(-1, 3)
        self.n = homes.shape[0]
        self.dyn = dyn
        self.p = homes.copy()
        self.v = np.zeros_like(self.p)
        self.a = np.zeros_like(self.p)
        self.ground_z = homes[:, 2].copy()
        self.landed = np.ones(self.n, dtype=bool)
        self.thrust = np.zeros(self.n, dtype=bool)
        self.a_cmd = np.zeros_like(self.p)
        self.steps = 0
        self._wind = np.asarray(dyn.wind_mps, dtype=float)
        self._rng = np.random.default_rng(dyn.seed)
        self._models: dict[str, PlantModel] = {}
        first = self.model_named(dyn.plant or DEFAULT_PLANT.get(personality, "px4_sih"))
        # One delay line long enough for every model a vehicle may switch to.
        k = max(int(m.delay_steps(dyn.step_s).max()) for m in (first, *FITTED.values())) + 1
        self._queue = np.zeros((self.n, k, 3))
        self._rate = np.zeros_like(self.p)
        self._lagged = np.zeros_like(self.p)
        self._lagged_rate = np.zeros_like(self.p)  # second-order axes' d/dt of the lagged command
        self._names = [first.name] * self.n
        self._groups: list[tuple[PlantModel, slice | NDArray[np.int64]]] = [(first, slice(None))]

    # ------------------------------------------------------------------ models
    def model_named(self, name: str) -> PlantModel:
        """The model called ``name`` (``ideal`` takes the config's v_max / a_max), cached."""
        m = self._models.get(name)
        if m is None:
            m = self._models[name] = by_name(name, self.dyn.v_max_mps, self.dyn.a_max_mps2)
        return m

    def plant_model(self, i: int) -> PlantModel:
        """The plant vehicle i flies now."""
        return self._models[self._names[i]]

    def use_plant(self, i: int, name: str) -> None:
        """Vehicle i flies plant ``name`` from the next step on (its pipeline state is kept).
        ``DynamicsConfig.plant``, when set, overrides every personality's choice."""
        name = self.dyn.plant or name
        if self._names[i] == name:
            return
        self.model_named(name)
        self._names[i] = name
        by: dict[str, list[int]] = {}
        for j, nm in enumerate(self._names):
            by.setdefault(nm, []).append(j)
        if len(by) == 1:
            self._groups = [(self._models[name], slice(None))]
        else:
            self._groups = [(self._models[nm], np.array(ix)) for nm, ix in by.items()]

    def feed_forward(self, i: int) -> tuple[float, float, float]:
        """The command (m/s², mission frame) that cancels what vehicle i's plant adds of its
        own now: its drag (:func:`~swarmgcs.core.dynamics.plant_drag`, air-relative) and bias,
        through its gain. What an autopilot's position/velocity loop ends up commanding with
        its integrators converged, fed forward instead (steady state without an offset)."""
        m = self.plant_model(i)
        a = m.arrays
        d = (plant_drag(m, self.v[i], self._wind) - a.bias) / a.gain
        return (float(d[0]), float(d[1]), float(d[2]))

    def lead_state(self, i: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Vehicle i's position and velocity one plant latency (delay + lag, per axis) ahead at
        its present acceleration: what the emulator's guidance acts on, as a real autopilot's
        loops are tuned around their own vehicle's latency (without it the PD guidance of a
        hold overshoots on the fitted plants)."""
        a = self.plant_model(i).arrays
        lead = a.delay + a.tau
        p, v, acc = self.p[i], self.v[i], self.a[i]
        pl = p + v * lead + 0.5 * acc * lead * lead
        vl = v + acc * lead
        return (float(pl[0]), float(pl[1]), float(pl[2])), (float(vl[0]), float(vl[1]), float(vl[2]))

    def hold_pipeline(self, i: int, u: Array) -> None:
        """Vehicle i's plant as if it had held setpoint ``u`` for ever (a replay's start)."""
        u = np.asarray(u, float)
        self._queue[i] = u
        self._rate[i] = u
        self._lagged[i] = u
        self._lagged_rate[i] = 0.0

    # ------------------------------------------------------------------ step
    def step(self, dt_s: float) -> Array:
        """Advance one step with ``self.a_cmd`` / ``self.thrust``; returns touchdown speeds
        (m/s, ≥ 0) of vehicles that reached the ground this step, 0 elsewhere."""
        thrust = self.thrust
        lifting = thrust & (self.a_cmd[:, 2] > 1e-9)
        stay = self.landed & ~lifting
        if len(self._groups) == 1:  # the common case: one model, the whole fleet in one call
            model = self._groups[0][0]
            state = PlantState(self.p, self.v, self._queue, self._rate, self._lagged, self._lagged_rate)
            state, acc = plant_step(state, model, self.a_cmd, dt_s, self._wind)
            p_next, v_next = state.p, state.v
            self._queue, self._rate, self._lagged = state.queue, state.rate, state.lagged
            if state.lagged_rate is not None:  # set by plant_step for second-order axes only
                self._lagged_rate = state.lagged_rate
        else:
            p_next = np.empty_like(self.p)
            v_next = np.empty_like(self.v)
            acc = np.empty_like(self.a)
            for model, ix in self._groups:
                state = PlantState(
                    self.p[ix], self.v[ix], self._queue[ix], self._rate[ix], self._lagged[ix], self._lagged_rate[ix]
                )
                state, a = plant_step(state, model, self.a_cmd[ix], dt_s, self._wind)
                p_next[ix], v_next[ix], acc[ix] = state.p, state.v, a
                self._queue[ix], self._rate[ix], self._lagged[ix] = state.queue, state.rate, state.lagged
                self._lagged_rate[ix] = state.lagged_rate
        falling = ~thrust
        if falling.any():
            # Motors off: free fall, not limited by any autopilot; the pipeline forgets.
            gravity = np.array([0.0, 0.0, -GRAVITY_MPS2])
            acc[falling] = gravity
            p_next[falling] = self.p[falling] + self.v[falling] * dt_s
            v_next[falling] = self.v[falling] + gravity * dt_s
            self._queue[falling] = 0.0
            self._rate[falling] = 0.0
            self._lagged[falling] = 0.0
            self._lagged_rate[falling] = 0.0
        if stay.any():
            p_next[stay] = self.p[stay]
            v_next[stay] = 0.0
            acc[stay] = 0.0
        below = (p_next[:, 2] < self.ground_z) | ((p_next[:, 2] <= self.ground_z) & (v_next[:, 2] <= 0.0))
        if below.any():
            touch = below & ~stay
            impact = np.where(touch, np.maximum(0.0, -v_next[:, 2]), 0.0)
            p_next[below, 2] = self.ground_z[below]
            v_next[below] = 0.0
            acc[below] = 0.0
        else:
            impact = np.zeros(self.n)
        self.p, self.v, self.a = p_next, v_next, acc
        self.landed = stay | below
        self.steps += 1
        return impact

    def measured_position(self, i: int) -> Array:
        """Position estimate of vehicle i: truth plus white noise of σ ``position_noise_m``."""
        if self.dyn.position_noise_m <= 0.0:
            return self.p[i]
        return self.p[i] + self._rng.normal(0.0, self.dyn.position_noise_m, 3)

    def measured_positions(self) -> Array:
        """Position estimates of all vehicles, ``(N, 3)`` (one noise draw per call)."""
        if self.dyn.position_noise_m <= 0.0:
            return self.p
        return self.p + self._rng.normal(0.0, self.dyn.position_noise_m, self.p.shape)
