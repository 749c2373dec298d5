"""Frozen configuration of the bridge: vehicles, dynamics, ports, timings and faults.

All times are *simulated* seconds unless a name says ``wall``. With ``speedup`` K, one simulated
second passes in 1/K wall seconds, and every autopilot timeout (COM_OF_LOSS_T, GUID_TIMEOUT,
heartbeat-loss failsafes) is counted in simulated time, as it would be inside a lock-stepped
SITL. A client running against a sped-up bridge must scale its own timers by K too.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from swarmgcs.world.frames import GeoOrigin

Personality = Literal["px4", "ardupilot"]

#: PX4 SITL's default home (``PX4_HOME_LAT/LON/ALT`` in PX4's ``rcS``): Zurich, 488 m AMSL.
#: Used when no mission gives an origin.
DEFAULT_ORIGIN = GeoOrigin(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0, x_bearing_deg=0.0)

#: Spacing of default homes (m along mission y) when none are given: far enough apart that
#: vehicles standing on the ground never touch (reason: a 0.5 m vehicle radius, twice over).
DEFAULT_HOME_SPACING_M = 2.0


@dataclass(frozen=True)
class LinkFault:
    """Faults on one direction of a link, applied to whole datagrams / byte chunks.

    ``loss``: probability in [0, 1] that a datagram is dropped. ``latency_s``: added delay
    (sim s). ``outages_s``: ``(start_s, end_s)`` windows of sim time (since bridge start) when
    nothing passes.
    """

    loss: float = 0.0
    latency_s: float = 0.0
    outages_s: tuple[tuple[float, float], ...] = ()

    @property
    def is_clean(self) -> bool:
        return self.loss <= 0.0 and self.latency_s <= 0.0 and not self.outages_s


@dataclass(frozen=True)
class LinkFaultRule:
    """Where a :class:`LinkFault` applies.

    ``vehicle``: sysid (1..N) or ``None`` for all; ``link``: 0 = the offboard / SERIAL0 link,
    1 = the GCS / second link, ``None`` for both; ``direction``: ``"up"`` (client → vehicle),
    ``"down"`` (vehicle → client) or ``"both"``.
    """

    fault: LinkFault
    vehicle: int | None = None
    link: int | None = None
    direction: Literal["up", "down", "both"] = "both"

    def matches(self, vehicle: int, link: int, direction: str) -> bool:
        return (
            (self.vehicle is None or self.vehicle == vehicle)
            and (self.link is None or self.link == link)
            and (self.direction == "both" or self.direction == direction)
        )


@dataclass(frozen=True)
class VehicleFailure:
    """A vehicle failure at sim time ``at_s`` (since bridge start).

    ``kind="motor"``: motors stop; the vehicle disarms, falls and keeps reporting (a STATUSTEXT
    says so). ``kind="power"``: it falls and goes silent (no more bytes out, none processed).
    """

    vehicle: int
    at_s: float
    kind: Literal["motor", "power"] = "motor"


@dataclass(frozen=True)
class FaultConfig:
    """Faults on demand: link rules (first match wins) and vehicle failures; ``seed`` for loss."""

    links: tuple[LinkFaultRule, ...] = ()
    failures: tuple[VehicleFailure, ...] = ()
    seed: int = 0

    @classmethod
    def from_mapping(cls, d: Any) -> FaultConfig:
        """From plain data, e.g. a mission's future ``emulator:`` section::

            {"seed": 3,
             "links": [{"vehicle": 1, "link": 0, "direction": "up", "loss": 0.2,
                        "latency_s": 0.05, "outages_s": [[10, 15]]}],
             "failures": [{"vehicle": 2, "at_s": 30, "kind": "motor"}]}

        Accepts mappings or objects with those attributes (a frozen schema dataclass).
        """

        def get(o: Any, key: str, default: Any = None) -> Any:
            return o.get(key, default) if isinstance(o, dict) else getattr(o, key, default)

        rules = tuple(
            LinkFaultRule(
                LinkFault(
                    float(get(r, "loss", 0.0)),
                    float(get(r, "latency_s", 0.0)),
                    tuple((float(a), float(b)) for a, b in get(r, "outages_s", ()) or ()),
                ),
                get(r, "vehicle"),
                get(r, "link"),
                get(r, "direction", "both"),
            )
            for r in get(d, "links", ()) or ()
        )
        failures = tuple(
            VehicleFailure(int(get(f, "vehicle")), float(get(f, "at_s")), get(f, "kind", "motor"))
            for f in get(d, "failures", ()) or ()
        )
        return cls(rules, failures, int(get(d, "seed", 0) or 0))

    def link_fault(self, vehicle: int, link: int, direction: str) -> LinkFault:
        for rule in self.links:
            if rule.matches(vehicle, link, direction):
                return rule.fault
        return LinkFault()


@dataclass(frozen=True)
class PortPlan:
    """Loopback ports, as the real simulators use them, for vehicle index ``i`` (0-based).

    PX4 SITL (``px4-rc.mavlink``): the offboard link sends from UDP ``14580+i`` to
    ``14540+i``; the GCS link sends from ``18570+i`` to ``14550`` (shared by all instances).
    ArduPilot SITL: SERIAL0 serves TCP on ``5760+10·i``, SERIAL1 (the second link) on
    ``5762+10·i``. ``offset`` shifts every port (tests use it to stay clear of a real SITL).

    ``one_port`` (issue 15): every vehicle's primary link on one port, instance 0's, as
    ``mavlink-router`` (its UDP endpoint, its TCP server on 5760) or a mesh radio presents a
    swarm: PX4 one UDP socket sending from ``14580`` to ``14540``, ArduPilot one TCP server on
    ``5760`` (every vehicle boots when a client connects there). The client tells the vehicles
    apart by system id; every vehicle hears everything it sends (a radio's broadcast; each
    autopilot ignores what is addressed to another). The second links stay one per vehicle.
    """

    px4_offboard_local: int = 14580
    px4_offboard_remote: int = 14540
    px4_gcs_local: int = 18570
    px4_gcs_remote: int = 14550
    ap_serial0: int = 5760
    ap_serial1: int = 5762
    ap_instance_step: int = 10
    #: TCP, the lock-step time server. Reason: 4560 is PX4 SITL's simulator (lockstep) port.
    lockstep: int = 4560
    offset: int = 0
    host: str = "127.0.0.1"
    one_port: bool = False

    def __post_init__(self) -> None:
        if self.host not in ("127.0.0.1", "localhost"):
            raise ValueError("sitl_bridge binds and sends on loopback only (127.0.0.1)")

    def px4(self, i: int) -> tuple[tuple[int, int], tuple[int, int]]:
        """``((offboard_local, offboard_remote), (gcs_local, gcs_remote))`` for PX4 instance i."""
        o = self.offset
        return (
            (self.px4_offboard_local + i + o, self.px4_offboard_remote + i + o),
            (self.px4_gcs_local + i + o, self.px4_gcs_remote + o),
        )

    def check(self, count: int, personality: str) -> None:
        """Raise ValueError if ``count`` vehicles' ports collide or leave 1..65535.

        PX4's own scheme breaks from instance 10 on: instance 10's offboard link would go to
        14540+10 = 14550, the port every instance's GCS link sends to, so one client would
        hear two vehicles on one port (PX4 SITL does exactly that). From instance 40 the
        offboard destination also meets instance 0's source port (14580). Move
        ``px4_gcs_remote`` (and for 40+ ``px4_offboard_local``) to run more PX4 vehicles.
        """
        if personality == "px4":
            local = [p for i in range(count) for p in (self.px4(i)[0][0], self.px4(i)[1][0])]
            offboard_remote = [self.px4(i)[0][1] for i in range(count)]
            if self.one_port:  # one offboard socket for all: instance 0's ports
                local = [self.px4(0)[0][0]] + [self.px4(i)[1][0] for i in range(count)]
                offboard_remote = offboard_remote[:1]
            gcs_remote = self.px4(0)[1][1]
            if gcs_remote in offboard_remote:
                clash = offboard_remote.index(gcs_remote)
                raise ValueError(
                    f"{count} px4 vehicles: instance {clash}'s offboard "
                    f"link would share port {gcs_remote} with the GCS link, as PX4 SITL's port "
                    "scheme does past 10 instances; set PortPlan.px4_gcs_remote elsewhere"
                )
            ports = local + offboard_remote + [gcs_remote]
        else:
            ports = [p for i in range(count) for p in self.ardupilot(i)]
            if self.one_port:  # one SERIAL0 server for all: instance 0's
                ports = [self.ardupilot(0)[0]] + [self.ardupilot(i)[1] for i in range(count)]
        if self.lockstep_port() in ports:
            raise ValueError(f"the lock-step port {self.lockstep_port()} collides with a vehicle's port")
        ports.append(self.lockstep_port())
        if len(set(ports)) != len(ports):
            raise ValueError(
                f"{count} {personality} vehicles: ports collide with this PortPlan "
                "(PX4's scheme allows 40 source ports; set px4_offboard_local elsewhere)"
            )
        if min(ports) < 1 or max(ports) > 65535:
            raise ValueError(f"{count} vehicles: ports out of range with offset {self.offset}")

    def for_count(self, count: int, personality: str) -> PortPlan:
        """This plan, with PX4's GCS link moved clear of the offboard links when ``count`` PX4
        vehicles would put instance 10's offboard link on it (:meth:`check`): to ``14540 + count``,
        the first port past the offboard block, as a PX4 user moves it (``mavlink start -o`` in
        ``px4-rc.mavlink``). A ground station that starts the emulator itself and does not listen
        on the GCS link flies more than 10 PX4 vehicles so (issue 12: grids of up to 25)."""
        clash = self.px4_gcs_remote - self.px4_offboard_remote
        if personality != "px4" or self.one_port or not 0 <= clash < count:
            return self
        return replace(self, px4_gcs_remote=self.px4_offboard_remote + count)

    def lockstep_port(self) -> int:
        """TCP port of the lock-step time server (:mod:`sitl_bridge.lockstep`)."""
        return self.lockstep + self.offset

    def ardupilot(self, i: int) -> tuple[int, int]:
        """``(serial0, serial1)`` TCP ports for ArduPilot instance i."""
        o = self.offset + self.ap_instance_step * i
        return self.ap_serial0 + o, self.ap_serial1 + o


@dataclass(frozen=True)
class DynamicsConfig:
    """The vehicles' plant (issue 11: :mod:`swarmgcs.core.plant_models`) and what surrounds it.

    ``plant``: ``None`` flies each personality's identified fit (PX4 → ``px4_sih``; ArduPilot →
    ``ardupilot`` when GUID_OPTIONS has bit 4 or 5 set, else ``ardupilot_guided``, following the
    parameter at run time); a name (``ideal``, ``px4_sih``, ``ardupilot``, ``ardupilot_guided``)
    flies that model on every vehicle; ``ideal`` is the article's point mass (§2.1) with
    ``v_max_mps`` / ``a_max_mps2``. ``physics_rate_hz``: fixed physics step. 100 Hz: twice the
    fastest telemetry stream (50 Hz), 10 ms resolution for failsafe timers (the ±1 tick of the
    tests) and for the fitted delays (the fits' 10 ms grid). ``wind_mps``: steady wind (mission
    frame) the plant's drag acts against (no effect on the drag-free ``ideal``).
    ``position_noise_m``: σ of white noise on the reported (not true) position. ``seed`` seeds
    noise.
    """

    physics_rate_hz: float = 100.0
    v_max_mps: float = 12.0  # PX4 MPC_XY_VEL_MAX default 12 m/s
    a_max_mps2: float = 5.0  # PX4 MPC_ACC_HOR_MAX default 5 m/s²
    plant: str | None = None
    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_noise_m: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.plant is not None:
            from swarmgcs.core.plant_models import by_name

            by_name(self.plant)  # ValueError naming the known plants

    @property
    def step_s(self) -> float:
        return 1.0 / self.physics_rate_hz


@dataclass(frozen=True)
class TimingConfig:
    """Autopilot timings a test may want to shorten; ``None`` takes the personality's default.

    ``ekf_origin_delay_s``: sim s after boot until the EKF has an origin (ArduPilot ~40 s fresh).
    ``land_disarm_delay_s``: sim s from touchdown in a landing mode to the automatic disarm.
    ``wait_for_client``: ArduPilot SITL does not start until a TCP client connects on SERIAL0.
    """

    ekf_origin_delay_s: float | None = None
    land_disarm_delay_s: float | None = None
    wait_for_client: bool | None = None


@dataclass(frozen=True)
class BridgeConfig:
    """Everything a :class:`sitl_bridge.bridge.Bridge` needs.

    ``homes_m``: mission-frame home (spawn point) of each vehicle, on the ground; default: a row
    along +y, ``DEFAULT_HOME_SPACING_M`` apart. ``world``: an optional ``swarmgcs`` World whose
    ``contacts()`` crash vehicles. ``telemetry_rate_hz``: LOCAL_POSITION_NED / GLOBAL_POSITION_INT
    rate on the primary link (PX4 streams it from boot; ArduPilot once asked, at the asked rate).
    ``params``: parameter overrides applied at boot (``(name, value)`` pairs).
    """

    count: int = 1
    personality: Personality = "px4"
    speedup: float = 1.0
    homes_m: tuple[tuple[float, float, float], ...] | None = None
    origin: GeoOrigin = DEFAULT_ORIGIN
    world: Any = None
    telemetry_rate_hz: float = 50.0
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    ports: PortPlan = field(default_factory=PortPlan)
    params: tuple[tuple[str, float], ...] = ()
    ardupilot_version: tuple[int, int, int] = (4, 7, 0)
    #: Lock-step virtual time (:mod:`sitl_bridge.lockstep`): physics advances only as far as the
    #: clients on ``ports.lockstep_port()`` granted; free-runs at ``speedup`` once they have gone.
    lockstep: bool = False
    #: Time holds at 0 until this many clients said hello (one per ``swarmgcs agent`` process).
    lockstep_clients: int = 1
    #: Each vehicle's MAVLink system id (a mission's ``vehicles[].sysid``); None: 1..N in order.
    sysids: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.lockstep_clients < 1:
            raise ValueError("lockstep_clients must be >= 1")
        if self.count < 1:
            raise ValueError("count must be >= 1")
        if self.personality not in ("px4", "ardupilot"):
            raise ValueError(f"unknown personality {self.personality!r} (px4 | ardupilot)")
        if self.speedup <= 0:
            raise ValueError("speedup must be > 0")
        if self.homes_m is not None and len(self.homes_m) != self.count:
            raise ValueError(f"{len(self.homes_m)} homes for {self.count} vehicles")
        if self.sysids is not None and (len(self.sysids) != self.count or len(set(self.sysids)) != self.count):
            raise ValueError(f"sysids {self.sysids}: one distinct system id per vehicle ({self.count})")
        if self.lockstep and self.ports.one_port:
            raise ValueError("one_port: not in lock step (the time server counts bytes per vehicle link)")
        self.ports.check(self.count, self.personality)

    def home_of(self, i: int) -> tuple[float, float, float]:
        """Mission-frame home of vehicle index i (0-based)."""
        if self.homes_m is not None:
            h = self.homes_m[i]
            return (float(h[0]), float(h[1]), float(h[2]))
        return (0.0, DEFAULT_HOME_SPACING_M * i, 0.0)
