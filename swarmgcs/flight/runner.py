"""The mission, phase by phase, as a sans-IO state machine (issue 5 §3–§5).

Phases: connect → preflight → configure (loss-of-setpoint behaviour set and read back) → launch
(arm, take off to the staging altitude; the strategy orders the steps) → staging → formation
(form up and traverse, the same :func:`~swarmgcs.core.swarm.swarm_step` as the simulator) →
finish (land or hold). Any failure, an interrupt or a lost vehicle switches to the shutdown:
every airborne vehicle is commanded to its safe stop (PX4 hold, ArduPilot BRAKE), then to land,
each command acknowledged or retried, before the runner is done.

The phases are data (:mod:`swarmgcs.flight.phases`: an enum, the sequence, the table of legal
transitions, which raises on any other); each phase's body is a generator method: each ``yield``
hands control back until the next :meth:`step`, so a phase reads top to bottom yet needs no
event loop and no clock of its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Iterable
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from swarmgcs.autopilots import AutopilotStrategy, strategy_for
from swarmgcs.autopilots.base import CommandSpec, UnsupportedAutopilot, recovers_from_setpoint_loss
from swarmgcs.core.aetipc import AetipcParams
from swarmgcs.core.apf_astar import ApfPlan, apf_init, apf_step
from swarmgcs.core.avoidance_loop import AvoidanceState
from swarmgcs.core.dynamics import PlantModel, predict_held
from swarmgcs.core.fly_to import FlyToState, fly_to_init, fly_to_step
from swarmgcs.core.observer import ObserverState
from swarmgcs.core.plant_models import by_name
from swarmgcs.core.reference import segment_duration_s
from swarmgcs.core.swarm import SwarmPlan, observer_params, safety_plan, swarm_init, swarm_step
from swarmgcs.errors import IllegalTransition
from swarmgcs.flight.outcome import FlightError, Outcome
from swarmgcs.flight.phases import GROUND_STATION_SEQUENCE, Phase, advance
from swarmgcs.flight.status import SwarmStatus, VehicleStatus
from swarmgcs.mavlink.codec import MAVLinkMessage, mavlink
from swarmgcs.mavlink.link import COMMAND_RETRIES, Request, RequestState, VehicleLink
from swarmgcs.mavlink.router import LinkPlan, LinkRouter
from swarmgcs.mavlink.signing import SigningConfig
from swarmgcs.mission.schema import Mission
from swarmgcs.record.safety import SafetyCount
from swarmgcs.record.trajectory import Trajectory
from swarmgcs.world.world import World

Array = NDArray[np.float64]
#: A phase's body: each ``yield`` hands control back until the next :meth:`FlightRunner.step`.
Steps = Generator[None, None, Any]
EventSink = Callable[..., None]

#: Staging is reached within 1 m and 0.5 m/s of every staging point (the form-up then closes it).
STAGING_TOLERANCE_M = 1.0
STAGING_SPEED_MPS = 0.5
#: Take-off counts as done 1 m below the staging altitude: the staging phase flies the rest.
_TAKEOFF_MARGIN_M = 1.0
#: PX4 accepts OFFBOARD only once setpoints stream at more than 2 Hz; stream this long first.
_PRE_OFFBOARD_STREAM_S = 1.0
#: A vehicle with no telemetry for this long is lost and the mission ends (issue 15 part 5: a
#: 3 s outage is survived). Reason: ArduPilot's own GCS failsafe, FS_GCS_TIMEOUT, defaults to
#: 5 s; meanwhile a stale vehicle is sent nothing, so its own setpoint failsafe holds it.
_LOST_S = 5.0
#: A vehicle seen in its own loss-of-setpoint failsafe (PX4 hold after COM_OF_LOSS_T) may take
#: this long to show offboard again before the mission ends: it returns by itself when setpoints
#: arrive, and its 1 Hz heartbeat shows it within 1 s, 3 s with two of them lost.
_FAILSAFE_RECOVERY_S = 3.0
#: A vehicle whose telemetry is stale when the shutdown starts (often why it started) gets each
#: stop command 4 times (MAVSDK's 1 + 3 retries, 2 s), not 16: it may not be able to answer,
#: and its landing should not wait 8 s for an ACK that cannot come.
_BLIND_RETRIES = 3
#: Above this downlink loss a link is lossy: the keep-alive shortens and a changed setpoint is
#: sent twice (:meth:`_repeat_new_setpoints`). Reason: a clean loopback or radio link loses well
#: under 1 %; below 2 % the flight stays exactly the clean one (a datagram the kernel drops on a
#: loaded host must not change results).
_LOSSY_LINK = 0.02
#: A PX4 OFFBOARD switch refused TEMPORARILY_REJECTED (the stream looked too sparse: a lossy
#: link) is asked again this many times (MAVLink: "retrying later should work").
_OFFBOARD_RETRIES = 5
#: After the shutdown's LAND is acknowledged, wait this long for a heartbeat (1 Hz) to show it.
_CONFIRM_S = 2.5
#: Telemetry older than this is not extrapolated further (it is stale, and flagged).
_MAX_PREDICTION_S = 0.5
#: Setpoints remembered per vehicle: more than the 0.5 s prediction window at 50 Hz.
_HISTORY = 32
#: Seconds after touchdown a vehicle may take to disarm itself (PX4 COM_DISARM_LAND 2 s,
#: ArduPilot's LAND disarm; 10 s is ample) before the ground station disarms it.
_AUTO_DISARM_S = 10.0
#: A vehicle this high (m above home) is still flying: disarmed there, it fell.
_LANDED_ALT_M = 0.5
#: Extra ticks of trajectory room beyond the mission time limit (staging, hold at the goal).
_TRAJECTORY_MARGIN_S = 60.0
#: SETUP_SIGNING has no answer: a vehicle shows it took the key by signing its next HEARTBEAT
#: (1 Hz on both autopilots). Resend every second (a lost datagram), give up after 5 s.
_PROVISION_RESEND_S = 1.0
_PROVISION_TIMEOUT_S = 5.0
#: A link dropping packets by its signing policy says so in the events at once, then at most this
#: often (s) while it goes on: an attack on the radio channel must not flood the log.
_DROP_EVENT_PERIOD_S = 1.0


def landing_points(mission: Mission, tunnel: Any) -> Array:
    """Where each vehicle lands after the goal, ``(N, 3)`` mission frame.

    The homes' ground pattern (distinct points by construction: vehicles boot there), carried
    from before the entrance to beyond the exit (its rearmost point as far past P_e on the exit's
    axis as the leader's staging is before P_s, turned with the tunnel), each at its staging
    altitude: no vehicle descends onto another or into the tunnel floor, and vehicles that fly
    above one another keep their altitude apart until they are over distinct points. Carried by
    the leader's point alone, a pattern reaching farther behind the leader than its staging
    distance put a landing point inside the exit: a grid of 12 (family ``mixed``, seed 10033)
    met the goal and then landed a vehicle onto the bore's floor, 2.7 m inside the exit plane.
    """
    from swarmgcs.core.formation import rotate_z

    homes = np.array([v.home_m for v in mission.vehicles], dtype=float)
    staging = np.array([v.staging_m for v in mission.vehicles], dtype=float)
    li = mission.leader_index
    back = float(np.linalg.norm(staging[li] - tunnel.centreline(0.0)))
    rel = homes - homes[li]
    rel[:, 2] = 0.0
    rel = rotate_z(rel, tunnel.heading(1.0) - tunnel.heading(0.0))
    tangent = tunnel.tangent(1.0)
    behind = max(0.0, -float((rel @ tangent).min()))  # the pattern's reach behind the leader
    out = tunnel.centreline(1.0) + (back + behind) * tangent + rel
    out[:, 2] = staging[:, 2]
    return out


class FlightRunner:
    """Flies ``mission`` over one :class:`VehicleLink` per vehicle (mission order).

    ``names``: each vehicle's MAVLink URL (one port each, used in every message), or a
    :class:`~swarmgcs.mavlink.router.LinkPlan` of ports that several vehicles may share (issue
    15): :meth:`receive` and :meth:`take_outgoing` then speak of ports, the router in between.
    ``events(kind, t_s, **fields)`` receives phase changes, triggers, transmissions and failsafes
    (for the JSON-lines log).
    ``stall_budget_s``: mission seconds the caller's loop may stall without sending (at speedup
    K a wall-clock stall costs K times as much mission time); the keep-alive leaves room for it.
    ``signing``: MAVLink 2 signing on every link (link ids ``link_id_base`` + mission index);
    with ``signing.provision`` the connect phase sends each vehicle the key (SETUP_SIGNING).
    """

    def __init__(
        self,
        mission: Mission,
        world: World,
        names: list[str] | LinkPlan,
        events: EventSink | None = None,
        stall_budget_s: float = 0.0,
        signing: SigningConfig | None = None,
        link_id_base: int = 0,
    ) -> None:
        plan = names if isinstance(names, LinkPlan) else LinkPlan.one_per_vehicle(names)
        if len(plan.ports) != len(mission.vehicles):
            raise ValueError(f"{len(plan.ports)} links for {len(mission.vehicles)} vehicles")
        self.mission = mission
        self.world = world
        self.router = LinkRouter(plan)
        names = [plan.name(v) for v in range(len(plan.ports))]
        self.names = names
        self.signing = signing
        self.links = [
            VehicleLink(name, mission.origin.geo(), signing=signing, link_id=link_id_base + i, sysid=plan.sysids[i])
            for i, name in enumerate(names)
        ]
        self._signing_reported = signing is None
        self._drops_seen = [0] * len(names)
        self._next_drop_event_s = [-math.inf] * len(names)
        self.strategies: list[AutopilotStrategy | None] = [None] * len(names)
        self._events = events or (lambda kind, t_s, **f: None)
        self.now_s = 0.0
        self.phase = Phase.IDLE
        self.outcome: Outcome | None = None
        self.error: str | None = None
        self.done = False
        self._gen: Steps = self._main()
        self._in_shutdown = False
        self._interrupt: Outcome | None = None
        self._interrupt_reason = ""
        # Setpoint streaming: what each vehicle holds and when it was last sent.
        self._streaming = np.zeros(len(names), dtype=bool)
        self._held = np.zeros((len(names), 3))
        #: The disturbance observer's memory, carried from one phase to the next (issue 11).
        self._observer: ObserverState | None = None
        #: Each tick's velocity as measured and what each vehicle held then (the observer's input).
        self._observed: tuple[Array, Array] | None = None
        #: The least maximum tilt the vehicles reported (deg), None until read (or unread).
        self.tilt_deg: float | None = None
        self._last_sent_s = np.full(len(names), -math.inf)
        self.setpoints_sent = np.zeros(len(names), dtype=np.int64)
        self.triggers = np.zeros(len(names), dtype=np.int64)
        self._error_m: Array | None = None
        self._stale = np.zeros(len(names), dtype=bool)
        #: When each vehicle was first seen in its own loss-of-setpoint failsafe (nan: it is not).
        self._failsafe_since = np.full(len(names), math.nan)
        #: Vehicles whose setpoint changed on the last tick, over a lossy link: sent again.
        self._repeat = np.zeros(len(names), dtype=bool)
        self.trajectory: Trajectory | None = None
        #: The avoidance step's memory as of the last formation tick (the bus publishes its
        #: ``r_nb``, ``t_nb``); None before the formation phase or with avoidance off.
        self.avoidance: AvoidanceState | None = None
        #: What the safety filter did, over staging, the formation phase and the finish (issue 12).
        self.safety = SafetyCount(len(names))
        self.reached_goal = False
        self.formation_time_s = 0.0
        self.tick_misses = 0
        self.ticks = 0
        #: Control periods that passed without a tick (a tick ran that many periods late).
        self.ticks_skipped = 0
        self._next_tick_s: float | None = None  #: when the next control tick is due (mission s)
        self._progress = 0.0
        self._arm_commanded = False
        self.stall_budget_s = stall_budget_s
        #: The last setpoints per vehicle, oldest first (send time; −inf where none yet), for the
        #: state prediction: arrays, so a tick reads them without building any.
        self._sent_times = np.full((len(names), _HISTORY), -np.inf)
        self._sent_accels = np.zeros((len(names), _HISTORY, 3))
        self.tick_inputs_s: list[float] = []  #: receive times of the telemetry the last tick used
        #: Called with ``(t_s, p, v)`` on every control tick after the checks (the bus publishes
        #: from it, issue 6); None: nothing.
        self.tick_observer: Callable[[float, Array, Array], None] | None = None

    # --- the I/O boundary -----------------------------------------------------------------
    def receive(self, index: int, data: bytes, now_s: float, datagram: bool = False) -> list[Any]:
        """Bytes from port ``index`` (vehicle ``index``'s with one port each); returns the decoded
        messages."""
        return [msg for _, msg in self.receive_routed(index, data, now_s, datagram)]

    def receive_routed(
        self, port: int, data: bytes, now_s: float, datagram: bool = False
    ) -> list[tuple[int | None, MAVLinkMessage]]:
        """Bytes from ``port``, decoded by the link of the vehicle they came from (its signing
        checks them there); returns the messages as ``(vehicle index, message)``, vehicle None
        for a system not in the mission (on a shared port: counted, not decoded twice)."""
        router = self.router
        whole = router.whole(port)
        if whole is not None:
            msgs = self._link_receive(whole, data, now_s, datagram)
            router.note(port, msgs)
            return [(whole, msg) for msg in msgs]
        out: list[tuple[int | None, MAVLinkMessage]] = []
        for v, frame in router.receive(port, data, datagram):
            if v is None:
                out.append((None, frame))
                continue
            out.extend((v, msg) for msg in self._link_receive(v, bytes(frame.get_msgbuf()), now_s, True))
            if router.bound[v] is None and self.links[v].target is not None:
                router.bind(v, port)
        return out

    def _link_receive(self, index: int, data: bytes, now_s: float, datagram: bool) -> list[MAVLinkMessage]:
        """Bytes for vehicle ``index``'s link; what its signing drops is reported as an event."""
        link = self.links[index]
        msgs = link.receive(data, now_s, datagram)
        if link.signing is not None and link.signing.counters.dropped != self._drops_seen[index]:
            if now_s >= self._next_drop_event_s[index]:
                self._drops_seen[index] = link.signing.counters.dropped
                self._next_drop_event_s[index] = now_s + _DROP_EVENT_PERIOD_S
                vid = self.mission.vehicles[index].id
                self._events("signing_dropped", now_s, vehicle=vid, **link.signing.counters.as_dict())
        return msgs

    def set_wall_time(self, unix_s: float) -> None:
        """The wall clock now (UTC s since 1970), for the signing timestamps only (mission time
        runs apart from it at a speedup): the runtime reports it before each step."""
        for link in self.links:
            link.set_wall_time(unix_s)

    def signing_counts(self) -> dict[str, dict[str, int]] | None:
        """Each vehicle's (by id) incoming packets by signature; None without signing."""
        if self.signing is None:
            return None
        return {
            str(v.id): lk.signing.counters.as_dict()
            for v, lk in zip(self.mission.vehicles, self.links, strict=True)
            if lk.signing is not None
        }

    def take_outgoing(self) -> list[tuple[int, bytes]]:
        """What to send, as ``(port, bytes)``."""
        return [(p, data) for _, p, data in self.take_outgoing_routed()]

    def take_outgoing_routed(self) -> list[tuple[int, int, bytes]]:
        """What to send, as ``(vehicle index, port, bytes)``: a vehicle not yet heard on a port
        it shares gets its bytes (its GCS heartbeat) on every port it may be heard on."""
        out: list[tuple[int, int, bytes]] = []
        ports_of = self.router.ports_of
        for v, link in enumerate(self.links):
            data_out = link.take_outgoing()
            if data_out:
                ports = ports_of(v)
                out.extend((v, p, data) for data in data_out for p in ports)
        return out

    def interrupt(self, outcome: Outcome = Outcome.INTERRUPTED, reason: str | None = None) -> None:
        """Ctrl+C, SIGTERM or a failure outside the runner: stop the mission at the next step and
        bring every vehicle down safely. ``reason`` is what the user is told."""
        if self._interrupt is None:
            self._interrupt = outcome
            self._interrupt_reason = reason or {
                Outcome.INTERRUPTED: "interrupted (Ctrl+C)",
                Outcome.TERMINATED: "terminated (SIGTERM)",
            }.get(outcome, "stopped")

    def step(self, now_s: float) -> None:
        """Advance the mission to ``now_s`` (mission seconds)."""
        if self.done:
            return
        self.now_s = now_s
        for link in self.links:
            link.poll(now_s)
        if self._interrupt is not None and not self._in_shutdown:
            self._gen.close()
            self._begin_shutdown(
                FlightError(f"{self._interrupt_reason}: every vehicle brought to a safe stop", self._interrupt)
            )
        self._keepalive()
        try:
            next(self._gen)
        except StopIteration:
            if self._in_shutdown:
                self.done = True
            else:  # the mission itself finished
                self.outcome = Outcome.COMPLETED
                self.done = True
                self._event("done", outcome=self.outcome.name)
        except FlightError as exc:
            if self._in_shutdown:  # a failure while shutting down: report, stop
                self.error = f"{self.error}; {exc}" if self.error else str(exc)
                self.done = True
            else:
                self._begin_shutdown(exc)
        except UnsupportedAutopilot as exc:
            self._begin_shutdown(FlightError(str(exc), Outcome.FAILED))
        if self.done and not self._signing_reported:
            self._signing_reported = True
            self._event("signing", vehicles=self.signing_counts())

    def _begin_shutdown(self, exc: FlightError) -> None:
        self._in_shutdown = True
        self.outcome = exc.outcome
        self.error = str(exc)
        self._event("abort", reason=str(exc), outcome=exc.outcome.name)
        self._gen = self._shutdown()

    # --- helpers ----------------------------------------------------------------------------
    def _event(self, kind: str, **fields: Any) -> None:
        self._events(kind, self.now_s, **fields)

    def _set_phase(self, phase: Phase) -> None:
        """Enter ``phase`` (:func:`~swarmgcs.flight.phases.advance`: the table must allow it)."""
        try:
            self.phase = advance(self.phase, phase)
        except IllegalTransition as exc:  # a bug in the phase code: end the flight by the safe stop
            raise FlightError(str(exc)) from exc
        self._event("phase", phase=phase.value)

    def _wait(
        self, ready: Callable[[], bool], timeout_s: float, why: Callable[[], str], outcome: Outcome = Outcome.FAILED
    ) -> Steps:
        deadline = self.now_s + timeout_s
        while not ready():
            if self.now_s >= deadline:
                raise FlightError(why(), outcome)
            yield

    def _await(self, requests: Iterable[Request]) -> Steps:
        reqs = list(requests)
        while not all(r.done for r in reqs):
            yield
        failed = [r for r in reqs if r.state == RequestState.FAILED]
        if failed:
            raise FlightError("; ".join(r.error or r.label for r in failed))

    def _command(self, i: int, spec: CommandSpec, retries: int = COMMAND_RETRIES) -> Request:
        self._event("command", vehicle=self.mission.vehicles[i].id, command=spec.label)
        return self.links[i].command_long(spec.command, spec.params, self.now_s, label=spec.label, retries=retries)

    def plant(self) -> PlantModel:
        """The fitted plant of the autopilot flown (its lag sets the safety filter's horizon)."""
        m = self.mission
        personality = self.strategies[0].name if self.strategies and self.strategies[0] is not None else None
        return by_name(m.plant_name(personality), m.limits.v_max_mps, m.limits.a_max_mps2)

    def _strategy(self, i: int) -> AutopilotStrategy:
        s = self.strategies[i]
        assert s is not None
        return s

    def _home_amsl_m(self, i: int) -> float:
        home = self.links[i].telemetry.home
        if home is not None:
            return home[2]
        origin = self.links[i].telemetry.origin
        return origin[2] if origin is not None else self.mission.origin.alt_m

    def _airborne(self, i: int) -> bool:
        t = self.links[i].telemetry
        if t.landed_state:
            return t.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND
        return t.armed

    def _send_setpoint(self, i: int, accel_m: Array) -> None:
        if self._stale[i]:
            # Flying blind: nothing is sent, so the vehicle's own setpoint failsafe (PX4 hold,
            # ArduPilot brake) takes it after the timeout; the stream resumes with its telemetry.
            return
        self._held[i] = accel_m
        self._last_sent_s[i] = self.now_s
        self._sent_times[i, :-1] = self._sent_times[i, 1:]
        self._sent_times[i, -1] = self.now_s
        self._sent_accels[i, :-1] = self._sent_accels[i, 1:]
        self._sent_accels[i, -1] = accel_m
        self.setpoints_sent[i] += 1
        self.links[i].accel_setpoint(accel_m, self.now_s)

    def _repeat_new_setpoints(self, sent: NDArray[np.bool_], held: Array) -> None:
        """On a lossy link, a setpoint that changed what a vehicle holds is sent again on the
        next tick (unless a newer one goes then): a lost one then costs one tick, not a keep-alive
        period of flying the old acceleration. Call before this tick's sends."""
        again = self._repeat & ~sent & ~self._stale
        for i in np.flatnonzero(again):
            self._send_setpoint(int(i), self._held[i])
        lossy = np.array([lk.downlink_loss > _LOSSY_LINK for lk in self.links])
        self._repeat = sent & lossy & (np.abs(held - self._held).max(axis=1) > 0.0)

    def _keepalive_s(self) -> float:
        """The swarm's keep-alive: every strategy's, and short enough that a loop stall of
        ``stall_budget_s`` still lands inside the setpoint timeout (never under 0.1 s)."""
        timeout = self.mission.autopilot.setpoint_timeout_s
        # A lossy link (issue 15 part 5) sends more often: each link's downlink loss stands for
        # its uplink's too (the ground station cannot see what it loses on the way up).
        keeps = [
            s.keepalive_for(lk.downlink_loss if lk.downlink_loss > _LOSSY_LINK else 0.0)
            for s, lk in zip(self.strategies, self.links, strict=True)
            if s
        ]
        keep = min(keeps) if keeps else timeout / 2.5
        # never more often than every other control tick (0.1 s on a clean link, as before)
        return max(min(0.1, keep), 2.0 * self.mission.dt_s, min(keep, timeout - self.stall_budget_s))

    def _keepalive(self) -> None:
        """Outside the control loop (before OFFBOARD, between phases) keep the held setpoint alive."""
        streaming = np.flatnonzero(self._streaming)
        if not len(streaming):
            return
        keep = self._keepalive_s()  # once per step, not per vehicle: it runs on every pump
        for i in streaming:
            if self.strategies[i] is not None and self.now_s - self._last_sent_s[i] >= keep - 1e-9:
                self._send_setpoint(int(i), self._held[i])

    # --- the mission --------------------------------------------------------------------------
    #: The phases this runner flies, in order (:mod:`swarmgcs.flight.phases`).
    SEQUENCE: tuple[Phase, ...] = GROUND_STATION_SEQUENCE

    def _main(self) -> Steps:
        """The mission: each phase of :attr:`SEQUENCE` entered (the table checks the order),
        then its body run to the end."""
        bodies = self._phase_bodies()
        for phase in self.SEQUENCE:
            self._set_phase(phase)
            yield from bodies[phase]()

    def _phase_bodies(self) -> dict[Phase, Callable[[], Steps]]:
        """What each phase of :attr:`SEQUENCE` does (the shutdown is entered apart, on a failure)."""
        return {
            Phase.CONNECT: self._connect,
            Phase.PREFLIGHT: self._preflight,
            Phase.CONFIGURE: self._configure,
            Phase.LAUNCH: self._launch,
            Phase.STAGING: self._staging,
            Phase.FORMATION: self._formation,
            Phase.FINISH: self._finish,
        }

    def _connect(self) -> Steps:
        """Every vehicle's heartbeat, one vehicle per link, and each vehicle's autopilot strategy."""
        m = self.mission
        ap = m.autopilot
        yield from self._wait(
            lambda: all(lk.telemetry.heartbeat_s is not None for lk in self.links),
            ap.connect_timeout_s,
            lambda: (
                f"no heartbeat within {ap.connect_timeout_s:g} s from: "
                + self.router.missing([i for i, lk in enumerate(self.links) if lk.telemetry.heartbeat_s is None])
                + self._signing_hint()
            ),
            Outcome.CONNECT_FAILED,
        )
        shared = [
            f"{self.names[i]} (systems {', '.join(map(str, sorted({lk.target[0]} | lk.foreign_systems)))})"
            for i, lk in enumerate(self.links)
            if lk.foreign_systems and lk.target is not None and lk.sysid is None
        ]
        if shared:
            raise FlightError(
                "several vehicles answer on one link, so commands could reach the wrong one: "
                + "; ".join(shared)
                + ". Give each vehicle its own port, or fewer URLs than vehicles: then they are told"
                " apart by vehicles[].sysid."
            )
        for i, link in enumerate(self.links):
            s = strategy_for(link.telemetry.autopilot or 0, ap, self.names[i])
            self.strategies[i] = s
            link.param_encoding = s.param_encoding
            self._event(
                "autopilot", vehicle=m.vehicles[i].id, autopilot=s.name, sysid=link.target[0] if link.target else None
            )
        if self.signing is not None and self.signing.provision:
            yield from self._provision_signing()

    def _signing_hint(self) -> str:
        """Why a link may have heard nothing: its signing policy dropped what came."""
        dropped = sum(lk.signing.counters.dropped for lk in self.links if lk.signing is not None)
        if not dropped:
            return ""
        return (
            f" ({dropped} packets dropped as unsigned or not signed with our key: provision the "
            "vehicles with this key (--provision-signing) or check the key file)"
        )

    def _provision_signing(self) -> Steps:
        """SETUP_SIGNING to every vehicle (key + our timestamp, as MAVProxy's ``signing setup``),
        resent each second until the vehicle's HEARTBEAT comes signed with the key; then the link
        drops what its policy rejects. Over a link you trust only: the key travels in clear."""
        since = self.now_s
        pending = set(range(len(self.links)))
        next_send = self.now_s
        while pending:
            if self.now_s >= next_send:
                for i in sorted(pending):
                    self.links[i].send_setup_signing()
                next_send = self.now_s + _PROVISION_RESEND_S
            for i in sorted(pending):
                hb = self.links[i].telemetry.signed_heartbeat_s
                if hb is not None and hb >= since:
                    pending.discard(i)
                    self.links[i].signing.enforce()  # type: ignore[union-attr]
                    self._event("signing_provisioned", vehicle=self.mission.vehicles[i].id)
            if pending and self.now_s - since >= _PROVISION_TIMEOUT_S:
                raise FlightError(
                    f"no signed heartbeat within {_PROVISION_TIMEOUT_S:g} s of SETUP_SIGNING from: "
                    + ", ".join(self.names[i] for i in sorted(pending))
                    + " (a vehicle keyed already with another key ignores it: remove that key first, e.g. over USB)",
                    Outcome.CONNECT_FAILED,
                )
            if pending:
                yield

    def _preflight(self) -> Steps:
        """The telemetry streams requested (a refusal is a warning), then the pre-flight checks."""
        n = len(self.links)
        reqs = [
            self.links[i].set_message_interval(msgid, hz, self.now_s)
            for i in range(n)
            for msgid, hz in self._strategy(i).streams()
        ]
        while not all(r.done for r in reqs):
            yield
        for r in reqs:
            if r.state == RequestState.FAILED:  # not fatal: the vehicle may stream it anyway
                self._event("warning", message=r.error)
        yield from self._wait(
            lambda: all(
                self._strategy(i).preflight_problem(lk.telemetry, lk.has_origin) is None
                for i, lk in enumerate(self.links)
            ),
            self.mission.autopilot.preflight_timeout_s,
            lambda: (
                "pre-flight checks failed: "
                + "; ".join(
                    f"{self.names[i]}: {p}"
                    for i, lk in enumerate(self.links)
                    if (p := self._strategy(i).preflight_problem(lk.telemetry, lk.has_origin)) is not None
                )
            ),
        )

    def _configure(self) -> Steps:
        """The loss-of-setpoint parameters set and read back, then the tilt limit read."""
        n = len(self.links)
        specs = [(i, p) for i in range(n) for p in self._strategy(i).loss_params()]
        yield from self._await(self.links[i].param_set(p.name, p.value, p.param_type, self.now_s) for i, p in specs)
        reads = [(i, p, self.links[i].param_read(p.name, self.now_s)) for i, p in specs]
        yield from self._await(r for _, _, r in reads)
        for i, p, r in reads:
            if not math.isclose(r.result, p.value, rel_tol=1e-6, abs_tol=1e-6):
                raise FlightError(f"{self.names[i]}: {p.name} reads back {r.result:g}, not {p.value:g}")
            self._event("param", vehicle=self.mission.vehicles[i].id, name=p.name, value=r.result)
        yield from self._read_tilt()

    def _launch(self) -> Steps:
        """Offboard/guided, arm and take off, every vehicle at once, in the strategies' order."""
        orders = {self._strategy(i).launch for i in range(len(self.links))}
        if len(orders) > 1:
            raise FlightError(
                "a swarm mixing PX4 and ArduPilot vehicles is not supported yet (their launch orders differ)"
            )
        for step in orders.pop():  # every vehicle at once; each strategy builds its own commands
            yield from self._launch_step(step)

    def _finish(self) -> Steps:
        """Leave the tunnel and land (or hold); landed, every vehicle disarmed."""
        ap = self.mission.autopilot
        n = len(self.links)
        if ap.finish == "land":
            # A cross stacks vehicles above one another, some inside the tunnel: landing where
            # they are would put one on another or into the tunnel floor. Leave the tunnel first.
            yield from self._fly_to(self._landing_targets(), ap.takeoff_timeout_s, "the landing points")
        mode: Literal["land", "hold"] = "land" if ap.finish == "land" else "hold"
        yield from self._await(self._command(i, self._strategy(i).set_mode(mode)) for i in range(n))
        self._streaming[:] = False
        if mode == "land":
            yield from self._land()

    def _land(self) -> Steps:
        """Wait for every vehicle on the ground, then disarmed (by itself, else by us)."""
        ap = self.mission.autopilot
        n = len(self.links)

        def check() -> bool:
            for i, link in enumerate(self.links):
                t = link.telemetry
                if not t.armed and (t.relative_alt_m or 0.0) > _LANDED_ALT_M:
                    raise FlightError(
                        f"{self.names[i]}: disarmed {t.relative_alt_m:.1f} m up while landing"
                        + (f" ({link.recent_text(self.now_s)})" if link.recent_text(self.now_s) else "")
                    )
            return not any(self._airborne(i) for i in range(n))

        yield from self._wait(check, ap.land_timeout_s, lambda: "vehicles still airborne after the landing timeout")
        # Both autopilots disarm by themselves a few seconds after touchdown; a vehicle that
        # has not after _AUTO_DISARM_S is disarmed, so the mission never ends armed.
        landed_at = self.now_s
        yield from self._wait(
            lambda: not any(lk.telemetry.armed for lk in self.links) or self.now_s - landed_at >= _AUTO_DISARM_S,
            math.inf,
            lambda: "",
        )
        still = [i for i in range(n) if self.links[i].telemetry.armed]
        yield from self._await(self._command(i, self._strategy(i).arm(False)) for i in still)
        self._event("landed", disarmed_by_us=[self.mission.vehicles[i].id for i in still])

    def _launch_step(self, step: str) -> Steps:
        m = self.mission
        n = len(self.links)
        ap = m.autopilot
        if step == "offboard":
            # PX4 wants the setpoint stream first (zero acceleration holds the hover: the
            # autopilot compensates gravity); ArduPilot takes GUIDED on the ground without one.
            streams = np.array([self._strategy(i).stream_before_offboard for i in range(n)])
            if streams.any():
                self._held[streams] = 0.0
                self._streaming |= streams
                start = self.now_s
                yield from self._wait(lambda: self.now_s - start >= _PRE_OFFBOARD_STREAM_S, math.inf, lambda: "")
            yield from self._enter_offboard()
            yield from self._wait(
                lambda: all(
                    self._strategy(i).in_mode(lk.telemetry.custom_mode, "offboard") for i, lk in enumerate(self.links)
                ),
                5.0,
                lambda: (
                    "vehicles did not report the offboard/guided mode: "
                    + ", ".join(
                        f"{self.names[i]} in {self._strategy(i).mode_name(lk.telemetry.custom_mode)}"
                        for i, lk in enumerate(self.links)
                        if not self._strategy(i).in_mode(lk.telemetry.custom_mode, "offboard")
                    )
                ),
            )
        elif step == "arm":
            self._arm_commanded = True
            yield from self._await(self._command(i, self._strategy(i).arm()) for i in range(n))
            yield from self._wait(
                lambda: all(lk.telemetry.armed for lk in self.links),
                5.0,
                lambda: (
                    "vehicles did not report armed: "
                    + ", ".join(self.names[i] for i, lk in enumerate(self.links) if not lk.telemetry.armed)
                ),
            )
            self._event("armed")
        elif step == "takeoff":
            targets = [v.staging_m[2] - v.home_m[2] for v in m.vehicles]
            yield from self._await_takeoff(
                [self._command(i, self._strategy(i).takeoff(targets[i], self._home_amsl_m(i))) for i in range(n)]
            )

            def low() -> list[int]:
                return [
                    i
                    for i, lk in enumerate(self.links)
                    if lk.telemetry.relative_alt_m is None
                    or lk.telemetry.relative_alt_m < targets[i] - _TAKEOFF_MARGIN_M
                ]

            yield from self._wait(
                lambda: not low(),
                ap.takeoff_timeout_s,
                lambda: "take-off not complete: " + ", ".join(self.names[i] for i in low()),
            )
            self._event("airborne")

    def _enter_offboard(self) -> Steps:
        """Every vehicle commanded into offboard/guided; a TEMPORARILY_REJECTED refusal (PX4 saw
        the setpoint stream too sparse, a lossy link) is asked again, up to
        :data:`_OFFBOARD_RETRIES` times, after the stream's next send."""
        n = len(self.links)
        reqs = {i: self._command(i, self._strategy(i).set_mode("offboard")) for i in range(n)}
        tries = 0
        while True:
            while not all(r.done for r in reqs.values()):
                yield
            again = [i for i, r in reqs.items() if r.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
            if not again or tries >= _OFFBOARD_RETRIES:
                break
            tries += 1
            wait_until = self.now_s + self._keepalive_s()
            while self.now_s < wait_until:
                yield
            reqs.update({i: self._command(i, self._strategy(i).set_mode("offboard")) for i in again})
        yield from self._await(reqs.values())

    def _await_takeoff(self, requests: list[Request]) -> Steps:
        """:meth:`_await` for NAV_TAKEOFF, where a refusal of a retry is not a failure: the first
        attempt's ACK may have been lost with the vehicle already climbing, and ArduPilot refuses
        a take-off in the air (MAV_RESULT_FAILED). The climb that is awaited next is the check."""
        while not all(r.done for r in requests):
            yield
        failed = [r for r in requests if r.state == RequestState.FAILED and (r.attempts <= 1 or r.refusal is None)]
        if failed:
            raise FlightError("; ".join(r.error or r.label for r in failed))

    def _states(self) -> tuple[Array, Array]:
        """Every vehicle's mission-frame position and velocity now, and the staleness check.

        Telemetry is a little old when it is used (transport, scheduling; at speedup K every
        wall millisecond is K of mission time), and a setpoint sent now acts half a round trip
        later: each state is carried forward to then under the acceleration the vehicle holds
        (:func:`~swarmgcs.core.dynamics.predict`), its age measured through TIMESYNC.
        """
        n = len(self.links)
        p = np.empty((n, 3))
        v = np.empty((n, 3))
        limit = self.mission.autopilot.telemetry_stale_s
        v_max = self.mission.limits.v_max_mps
        start = np.empty(n)
        uplink = np.empty(n)
        for i, link in enumerate(self.links):
            p[i], v[i] = link.state_m()
            measured = link.telemetry.sample_time_s
            # to when a setpoint sent now takes effect: half a round trip from now
            uplink[i] = (link.telemetry.rtt_s or 0.0) / 2.0
            start[i] = math.nan if measured is None else max(measured, self.now_s - _MAX_PREDICTION_S)
        predict = ~np.isnan(start) & np.isfinite(self._sent_times[:, -1])
        end = self.now_s + uplink
        start[~predict] = end[~predict]  # nothing to carry forward: no sample time or no setpoint yet
        # The disturbance observer (issue 11) learns from the measurement as measured, with what
        # each vehicle held then; fed the prediction, its own estimate would feed back through it.
        measured_at = np.where(np.isnan(start), self.now_s, start)
        self._observed = (v.copy(), self._held_at(measured_at - uplink))
        # what the plant adds of its own meanwhile (drag, bias, wind), as the observer estimates it
        extra = self._observer.d_hat if self._observer is not None and len(self._observer.d_hat) == n else 0.0
        p, v = predict_held(p, v, start, end, self._sent_times, self._sent_accels, uplink, v_max, extra)
        for i, link in enumerate(self.links):
            stale = link.telemetry_age_s(self.now_s)
            if stale > limit and not self._stale[i]:
                self._stale[i] = True
                self._event("telemetry_stale", vehicle=self.mission.vehicles[i].id, age_s=stale)
            elif stale <= limit and self._stale[i]:
                self._stale[i] = False
                self._event("telemetry_resumed", vehicle=self.mission.vehicles[i].id)
            if stale > _LOST_S:
                raise FlightError(f"{self.names[i]}: telemetry lost ({stale:.2f} s without LOCAL_POSITION_NED)")
        return p, v

    def _read_tilt(self) -> Steps:
        """Read each vehicle's maximum tilt and cap the commands at what the least of them can
        fly (issue 11; :meth:`Mission.for_autopilot`). A vehicle that does not answer keeps the
        mission's (or the autopilot's default) value, with a warning: it is not worth a flight."""
        n = len(self.links)
        reads = [
            (i, tp, self.links[i].param_read(tp.name, self.now_s))
            for i in range(n)
            if (tp := self._strategy(i).tilt_param) is not None
        ]
        while not all(r.done for _, _, r in reads):
            yield
        tilts = []
        for i, tp, r in reads:
            if r.state == RequestState.FAILED or r.result is None or not 0.0 < r.result * tp.deg_per_unit < 90.0:
                self._event(
                    "warning",
                    message=f"{self.names[i]}: {tp.name} not read ({r.error}); the mission's tilt limit is used",
                )
                continue
            tilts.append(r.result * tp.deg_per_unit)
            self._event("param", vehicle=self.mission.vehicles[i].id, name=tp.name, value=r.result)
        self.tilt_deg = min(tilts) if tilts else None
        self.mission = self.mission.for_autopilot(self._strategy(0).name, self.tilt_deg)
        self._event("command_limit", a_max_mps2=round(self.mission.limits.a_max_mps2, 3))

    def _held_at(self, t_s: Array) -> Array:
        """What each vehicle had been sent last before ``t_s`` (N,), from the setpoint memory."""
        n = len(t_s)
        k = np.count_nonzero(self._sent_times <= t_s[:, None], axis=1) - 1
        held = self._sent_accels[np.arange(n), np.maximum(k, 0)]
        return np.where((k >= 0)[:, None], held, 0.0)

    def _check_modes(self) -> None:
        for i, link in enumerate(self.links):
            s = self._strategy(i)
            t = link.telemetry
            if s.in_mode(t.custom_mode, "offboard") and not math.isnan(self._failsafe_since[i]):
                self._failsafe_since[i] = math.nan
                self._event("failsafe_recovered", vehicle=self.mission.vehicles[i].id)
            if not s.in_mode(t.custom_mode, "offboard"):
                if self._recovering(i):
                    continue
                self._event("failsafe", vehicle=self.mission.vehicles[i].id, mode=s.mode_name(t.custom_mode))
                reason = link.recent_text(self.now_s)
                raise FlightError(
                    f"{self.names[i]}: left offboard control, now {s.mode_name(t.custom_mode)}"
                    + (f" ({reason})" if reason else "")
                )
            if not t.armed:
                raise FlightError(
                    f"{self.names[i]}: disarmed in flight"
                    + (f" ({link.recent_text(self.now_s)})" if link.recent_text(self.now_s) else "")
                )

    def _recovering(self, i: int) -> bool:
        """Vehicle i is in its own loss-of-setpoint failsafe (a lossy link or an outage), since
        less than :data:`_FAILSAFE_RECOVERY_S`: it takes the stream back by itself."""
        s, t = self._strategy(i), self.links[i].telemetry
        if not t.armed or not recovers_from_setpoint_loss(s, t.custom_mode):
            return False
        if math.isnan(self._failsafe_since[i]):
            self._failsafe_since[i] = self.now_s
            self._event("failsafe_recovering", vehicle=self.mission.vehicles[i].id, mode=s.mode_name(t.custom_mode))
        return self.now_s - self._failsafe_since[i] < _FAILSAFE_RECOVERY_S

    def _control_ticks(self) -> Generator[tuple[float, Array, Array] | None, None, None]:
        """Yield ``(t, p, v)`` once per control tick (``None`` while waiting): the tick's time and
        every vehicle's state now, after the mode and staleness checks.

        A tick runs as soon as every vehicle has sent fresh telemetry within half a period of
        when it is due (so the freshest state is used at once: low telemetry-to-setpoint
        latency), and at the latest half a period after it was due. A tick that runs a whole
        period or more late is a deadline miss; the periods it overran are skipped
        (:attr:`ticks_skipped`), keeping the schedule's phase.

        The schedule is kept across phases and locks onto the telemetry's phase: when
        LOCAL_POSITION_NED streams at the control rate, each tick run on fresh telemetry moves
        the schedule half-way to when that telemetry arrived (at most a quarter period a tick),
        so the samples arrive mid-window and each tick runs the moment the last one is in.
        Without the lock, a schedule that drifted (the vehicles' clock slips, a stall) would
        leave telemetry arriving before the window opens, to wait up to half a period for it.
        Only the telemetry's arrival (as read) moves the schedule, by at most a quarter period
        a tick, never a late tick by itself, so a slow ground station still shows as misses.
        """
        dt = self.mission.dt_s
        lock = self._locks_to_telemetry()
        if self._next_tick_s is None:
            self._next_tick_s = self.now_s
        elif self._next_tick_s < self.now_s - 0.5 * dt:  # a gap between two phases: not a miss
            self._next_tick_s += dt * math.ceil((self.now_s - 0.5 * dt - self._next_tick_s) / dt)
        seen = [lk.telemetry.position_s or -math.inf for lk in self.links]
        while True:
            while True:
                due = self._next_tick_s
                fresh = all((lk.telemetry.position_s or -math.inf) > s for lk, s in zip(self.links, seen, strict=True))
                if self.now_s >= due + 0.5 * dt or (fresh and self.now_s >= due - 0.5 * dt):
                    break
                yield None
            late = self.now_s - due
            seen = [lk.telemetry.position_s or -math.inf for lk in self.links]
            if late >= dt:
                self.tick_misses += 1
                overran = math.floor(late / dt)
                self.ticks_skipped += overran
                due += overran * dt
            elif fresh and lock:
                due += min(max(0.5 * (max(seen) - due), -0.25 * dt), 0.25 * dt)
            self._next_tick_s = due + dt
            self.ticks += 1
            self.tick_inputs_s = seen
            self._check_modes()
            p, v = self._states()
            if self.tick_observer is not None:
                self.tick_observer(self.now_s, p, v)
            yield self.now_s, p, v

    def _locks_to_telemetry(self) -> bool:
        """Whether every vehicle was asked for LOCAL_POSITION_NED at the control rate."""
        rate = self.mission.control.rate_hz
        rates = [
            hz
            for s in self.strategies
            if s is not None
            for msgid, hz in s.streams()
            if msgid == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        ]
        return bool(rates) and all(math.isclose(hz, rate, rel_tol=1e-9) for hz in rates)

    def _landing_targets(self) -> Array:
        """Where the vehicles this runner flies land (:func:`landing_points`); an agent flies one."""
        return landing_points(self.mission, self.world.tunnel)

    def _staging(self) -> Steps:
        """Fly from the take-off point to the staging positions with the same AETIPC law."""
        targets = np.array([v.staging_m for v in self.mission.vehicles], dtype=float)
        yield from self._fly_to(targets, self.mission.autopilot.takeoff_timeout_s, "the staging positions")

    def _fly_to(
        self, targets: Array, timeout_s: float, what: str, until: Callable[[float, Array, Array], bool] | None = None
    ) -> Steps:
        """Fly every vehicle to a fixed point ``targets`` (N, 3): the AETIPC law tracks a reference
        that moves from where each vehicle is to its target at a limited speed, all arriving
        together (:mod:`swarmgcs.core.fly_to`, ``fly_to:`` in the mission; issue 11, item 5), until
        the reference is there and each vehicle within 1 m and under 0.5 m/s of it (or, given
        ``until``, until ``until(t, p, v)``). The budget is the reference's own duration plus
        ``timeout_s`` (the whole budget of the step this replaced, so never less)."""
        m = self.mission
        params = AetipcParams.from_mission(m)
        start = self.now_s
        state: FlyToState | None = None
        obs_params = observer_params(m)
        safety = safety_plan(m, self.world, self.plant())
        limit_s = timeout_s
        self._streaming[:] = False  # the control loop sends from here on
        for tick in self._control_ticks():
            if tick is None:
                yield
                continue
            t, p, v = tick
            if state is None:  # the references start where the vehicles are (its first tick sends to all)
                state = fly_to_init(p, targets, m.fly_to, params, observer=obs_params, observer_state=self._observer)
                limit_s = timeout_s + segment_duration_s(state.plan, m.dt_s)
            if until is not None:
                if until(t, p, v):
                    return
            elif (
                state.reference_arrived
                and (np.linalg.norm(targets - p, axis=1) < STAGING_TOLERANCE_M).all()
                and (np.linalg.norm(v, axis=1) < STAGING_SPEED_MPS).all()
            ):
                return
            if t - start > limit_s:
                raise FlightError(f"{what} not reached in {limit_s:g} s")
            state, out = fly_to_step(
                state,
                p,
                v,
                t,
                t - start,
                params,
                m.transmission,
                self._keepalive_s(),
                obs_params,
                self._observed,
                safety,
            )
            self._observer = state.observer
            if out.safety is not None:
                self.safety.record(out.safety.acted, out.safety.unsafe_held)
            for i in np.flatnonzero(out.sent):
                self._send_setpoint(int(i), out.held_mps2[i])
            self._error_m = out.out.error_m
            yield

    def _formation_ticks(self, start_s: float) -> Generator[tuple[float, float, Array, Array] | None, None, None]:
        """:meth:`_control_ticks` for a formation phase begun at ``start_s``: ``(t, t − start, p,
        v)`` (``None`` while waiting); past the mission time limit the flight fails."""
        limit_s = self.mission.control.time_limit_s
        for now in self._control_ticks():
            if now is None:
                yield None
                continue
            t, p, v = now
            if t - start_s > limit_s:
                raise FlightError(f"the goal was not reached within the mission time limit ({limit_s:g} s)")
            yield t, t - start_s, p, v

    def _begin_record(self, m: Mission, ids: tuple[int, ...], leader: int) -> Trajectory:
        """The formation phase's trajectory, sized for the mission time limit."""
        cap = int((m.control.time_limit_s + _TRAJECTORY_MARGIN_S) * m.control.rate_hz) + 2
        self.trajectory = Trajectory(ids, leader, cap)
        return self.trajectory

    def _formation(self) -> Steps:
        """Form up and traverse: the simulator's swarm step on telemetry (issue 5 §4)."""
        m = self.mission
        n = len(self.links)
        p0, _ = self._states()
        plan = SwarmPlan.build(m, self.world, p0[m.leader_index], self.plant())
        state = swarm_init(n, plan)
        state = state._replace(
            transmission=state.transmission._replace(held_mps2=self._held.copy(), t_sent_s=self._last_sent_s.copy())
        )
        if self._observer is not None and state.observer is not None and len(self._observer.d_hat) == n:
            state = state._replace(observer=self._observer)  # what staging has learnt of each vehicle
        # The APF-A* baseline (issue 13, `--method apf-astar`): its step in place of the swarm's,
        # from the same bookkeeping; it sends every tick, so keep-alive and observer are unused.
        baseline = ApfPlan.build(plan, p0) if m.control.method == "apf_astar" else None
        apf = apf_init(n, baseline)._replace(swarm=state) if baseline is not None else None
        tr = self._begin_record(m, tuple(v.id for v in m.vehicles), plan.leader)
        self.avoidance = state.avoidance
        for now in self._formation_ticks(self.now_s):
            if now is None:
                yield
                continue
            t, tm, p, v = now
            # The swarm step's transmission clock is mission time; keep-alive from the strategies.
            if baseline is not None and apf is not None:
                apf, tick = apf_step(apf, baseline, p, v, t)
                state = apf.swarm
            else:
                state, tick = swarm_step(state, plan, p, v, t, self._keepalive_s(), self._observed)
            self._observer, self.avoidance = state.observer, state.avoidance
            if tick.safety is not None:
                self.safety.record(tick.safety.acted, tick.safety.unsafe_held)
            self._repeat_new_setpoints(tick.sent, tick.held_mps2)
            for i in np.flatnonzero(tick.sent & ~self._stale):
                self._send_setpoint(int(i), tick.held_mps2[i])
                self._event(
                    "setpoint",
                    vehicle=m.vehicles[i].id,
                    accel_m=tick.held_mps2[i].round(4).tolist(),
                    trigger=bool(tick.fired[i]),
                )
            self.triggers += tick.fired
            self._error_m = tick.error_m
            self._progress = float(state.reference.s_m / plan.path.length_m)
            if tr.length < tr.capacity:
                tr.record(
                    tm,
                    p,
                    v,
                    tick.p_d,
                    tick.v_d,
                    tick.held_mps2,
                    tick.threshold_m,
                    tick.fired,
                    tick.sent,
                    tick.closest.t,
                )
            self.formation_time_s = tm
            if tick.reached:
                self.reached_goal = True
                self._event("goal", mission_time_s=tm)
                return
            yield

    def _shutdown(self) -> Steps:
        """Safe stop then land for every airborne vehicle, each command acknowledged or retried;
        a vehicle armed on the ground is disarmed."""
        self._set_phase(Phase.SHUTDOWN)
        n = len(self.links)
        known = [i for i in range(n) if self.links[i].target is not None and self.strategies[i] is not None]
        airborne = [i for i in known if self._airborne(i)]
        # Armed on the ground, by telemetry or because we asked (the heartbeat lags up to 1 s).
        grounded = [i for i in known if i not in airborne and (self.links[i].telemetry.armed or self._arm_commanded)]
        # Keep the setpoint stream alive at zero acceleration until the stop is acknowledged, so
        # PX4 does not fall into its own loss-of-offboard failsafe first.
        self._held[:] = 0.0
        self._streaming[:] = False
        self._streaming[airborne] = True
        failures: list[str] = []
        retries = {i: _BLIND_RETRIES if self._stale[i] else COMMAND_RETRIES for i in known}
        stages: list[dict[int, Request]] = [
            {i: self._command(i, self._strategy(i).arm(False), retries[i]) for i in grounded},
        ]
        while not all(r.done for r in stages[0].values()):
            yield
        # Each vehicle is told to land once its own stop is answered: a silent one holds up no other.
        stop = {
            i: self._command(i, self._strategy(i).set_mode(self._strategy(i).safe_stop), retries[i]) for i in airborne
        }
        land: dict[int, Request] = {}
        stages += [stop, land]
        while len(land) < len(airborne) or not all(r.done for r in land.values()):
            for i in [i for i, r in stop.items() if r.done and i not in land]:
                self._streaming[i] = False
                land[i] = self._command(i, self._strategy(i).set_mode("land"), retries[i])
            yield
        self._streaming[:] = False
        # Confirm by heartbeat (1 Hz) that the landing is under way, so the logs end on it.
        landing = [i for i in airborne if land[i].state == RequestState.DONE]
        deadline = self.now_s + _CONFIRM_S
        while self.now_s < deadline and not all(
            self._strategy(i).in_mode(self.links[i].telemetry.custom_mode, "land") for i in landing
        ):
            yield
        for stage in stages:
            for i, r in stage.items():
                if r.state == RequestState.FAILED:
                    failures.append(r.error or r.label)
                    self._event("shutdown_failed", vehicle=self.mission.vehicles[i].id, reason=r.error)
        self._event(
            "shutdown_done",
            airborne=[self.mission.vehicles[i].id for i in airborne],
            disarmed=[self.mission.vehicles[i].id for i in grounded],
            failures=failures,
        )
        if failures:
            raise FlightError("safe stop incomplete: " + "; ".join(failures), self.outcome or Outcome.FAILED)

    # --- status ------------------------------------------------------------------------------
    def status(self) -> SwarmStatus:
        """What the live view shows: phase, progress, each vehicle's link, mode and error."""
        limit = self.mission.autopilot.telemetry_stale_s
        elapsed = max(self.now_s, 1e-9)
        rows = []
        for i, (vc, link) in enumerate(zip(self.mission.vehicles, self.links, strict=True)):
            s = self.strategies[i]
            t = link.telemetry
            # A finished runner's clock stops while its link still takes telemetry: a sample newer
            # than the clock is fresh (age 0), not of negative age.
            age = max(link.telemetry_age_s(self.now_s), 0.0)
            hb_ok = link.heartbeat_age_s(self.now_s) < 3.0  # MAVSDK's connection timeout
            flags = tuple(
                f
                for f, on in (
                    ("STALE", math.isfinite(age) and age > limit),
                    ("LOST", not hb_ok and t.heartbeat_s is not None),
                )
                if on
            )
            rows.append(
                VehicleStatus(
                    vc.id,
                    "leader" if i == self.mission.leader_index else "follower",
                    hb_ok,
                    age if math.isfinite(age) else 0.0,
                    s.mode_name(t.custom_mode) if s else "?",
                    t.armed,
                    None if self._error_m is None else float(self._error_m[i]),
                    int(self.triggers[i]),
                    float(self.setpoints_sent[i]) / elapsed,
                    flags,
                )
            )
        return SwarmStatus(
            self.mission.name,
            self.phase.value,
            self.formation_time_s,
            min(max(self._progress, 0.0), 1.0),
            tuple(rows),
            self.error or "",
        )
