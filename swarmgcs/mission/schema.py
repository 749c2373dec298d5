"""The mission schema: immutable, typed configuration (design rule 4).

Defaults are the article's values where it gives them (source in the comment) and otherwise
the project's choice (reason in the comment; tuned on training seeds 0–999 only). Units are in
the names. ``missions/tunnel.yaml`` spells every value out with its source.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from swarmgcs.mission.fields import param
from swarmgcs.world.frames import GeoOrigin

if TYPE_CHECKING:
    from swarmgcs.world.world import World

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class OriginConfig:
    """Geodetic anchor of the mission frame (mission (0,0,0)), and the bearing of its x axis."""

    lat_deg: float = param(ge=-90.0, le=90.0)
    lon_deg: float = param(ge=-180.0, le=180.0)
    alt_m: float = param(ge=-500.0, le=9000.0)
    x_bearing_deg: float = param(0.0, ge=-360.0, le=360.0)

    def geo(self) -> GeoOrigin:
        return GeoOrigin(self.lat_deg, self.lon_deg, self.alt_m, self.x_bearing_deg)


@dataclass(frozen=True)
class ControlConfig:
    rate_hz: float = param(50.0, gt=0.0, le=1000.0)  # issue 2: 50 Hz control
    time_limit_s: float = param(240.0, gt=0.0)  # ends a run that never reaches the goal
    goal_tolerance_m: float = param(1.0, gt=0.0)  # issue 2: leader within 1 m of P_e, followers of their slots
    goal_hold_s: float = param(2.0, ge=0.0)  # issue 2: held for 2 s
    # issue 13: the article's method, or its APF-A* baseline (§3.1.3) for the comparison
    method: Literal["aetipc", "apf_astar"] = "aetipc"


@dataclass(frozen=True)
class TunnelConfig:
    start_m: Vec3 = (10.0, 0.0, 20.0)  # Table 1 P_s
    end_m: Vec3 = (90.0, 0.0, 20.0)  # Table 1 P_e
    bend_m: float = param(20.0, ge=0.0)  # Table 1 h
    base_radius_m: float = param(20.0, gt=0.0)  # Table 1 R_b
    radius_variation: float = param(0.3, ge=0.0, lt=1.0)  # Table 1 α_r
    min_radius_m: float = param(15.0, gt=0.0)  # Table 1 r_min
    mesh_path_points: int = param(80, ge=2)  # Table 1 N_path
    mesh_segments: int = param(30, ge=3)  # Table 1 N_seg
    # issue 15: the bore's wall as a mesh file (STL, OBJ, PLY; mission frame, m), relative to the
    # mission file; its centreline and radius are fitted (swarmgcs.world.mesh_tunnel) and the
    # analytic keys above are not used
    mesh: str | None = None

    def __post_init__(self) -> None:
        if self.start_m == self.end_m:
            raise ValueError("end_m: must differ from start_m")


@dataclass(frozen=True)
class ObstacleBandConfig:
    count: int = param(ge=0)
    from_m: float = param(ge=0.0)
    to_m: float = param(ge=0.0)

    def __post_init__(self) -> None:
        if self.to_m < self.from_m:
            raise ValueError(f"to_m: must be >= from_m ({self.from_m}), got {self.to_m}")


@dataclass(frozen=True)
class ObstaclesConfig:
    radius_m: float = param(1.0, gt=0.0)  # §3.1.2 r_o
    bands: tuple[ObstacleBandConfig, ...] = ()  # §3.1.2 groups
    radial_fraction_max: float = param(0.6, ge=0.0, lt=1.0)
    min_spacing_m: float = param(4.0, ge=0.0)
    density_sigma_m: float = param(5.0, gt=0.0)  # §3.1.2 σ


@dataclass(frozen=True)
class LimitsConfig:
    v_max_mps: float = param(12.0, gt=0.0)  # Table 1
    a_max_mps2: float = param(10.0, gt=0.0)  # Table 1
    uav_radius_m: float = param(0.5, gt=0.0)  # §3.1.2 r_uav
    safety_margin_m: float = param(0.2, ge=0.0)  # §3.1.2 δ (d_safe = r_o + r_uav + δ)
    # issue 11: the vehicles' maximum tilt (PX4 MPC_TILTMAX_AIR, ArduPilot ANGLE_MAX); commands
    # are capped at tilt_fraction·g·tan(tilt) (the ideal plant: a_max only). 0: the autopilot's
    # default (PX4 45°, ArduPilot 30°).
    tilt_max_deg: float = param(0.0, ge=0.0, lt=90.0)
    tilt_fraction: float = param(0.9, gt=0.0, le=1.0)


@dataclass(frozen=True)
class VehicleConfig:
    id: int = param(ge=1, le=255)  # MAVLink system id and the article's UAV number
    slot: Vec3 = (0.0, 0.0, 0.0)  # standard offset from the leader in spacings: forward, left, up
    home_m: Vec3 = (0.0, 0.0, 0.0)  # takeoff point (mission frame, on the ground)
    staging_m: Vec3 = (0.0, 0.0, 0.0)  # airborne start point outside the entrance
    url: str | None = None  # MAVLink URL of this vehicle (``swarmgcs fly``); none: the emulator
    #: MAVLink system id this vehicle answers as on a link shared by several (issue 15); None: its
    #: ``id``. Reason for 1..254: 0 is the broadcast address, 255 the ground stations' id.
    sysid: int | None = param(None, ge=1, le=254)

    @property
    def system_id(self) -> int:
        """The MAVLink system id this vehicle is matched by: ``sysid``, else ``id``."""
        return self.id if self.sysid is None else self.sysid


@dataclass(frozen=True)
class FormationConfig:
    leader_id: int = param(3, ge=1)  # §3.1.4: UAV 3 leads
    spacing_m: float = param(8.0, gt=0.0)  # Table 1, §3.1.4 d_spacing
    sigma_base: float = param(1.0, gt=0.0)  # §2.5.1 σ_base
    ref_radius_m: float = param(20.0, gt=0.0)  # §2.5.1 r_ref
    beta_v: float = param(0.0, ge=0.0, le=1.0)  # §2.5.1 β_v
    stretch_speed_mps: float = param(5.0, ge=0.0)  # §3.1.4 v_thresh
    stretch_spm: float = param(0.02, ge=0.0)  # §3.1.4 κ (s/m)
    stretch_max: float = param(0.2, ge=0.0)  # §3.1.4 "up to 20 %"
    recovery_distance_m: float = param(35.0, gt=0.0)  # §3.1.4 d_recovery
    slowdown_alpha: float = param(1.2, gt=0.0)  # §3.1.4 α_slowdown
    slowdown_min: float = param(0.5, gt=0.0, le=1.0)  # §3.1.4 lower clip of η
    formup_tolerance_m: float = param(1.5, gt=0.0)
    formup_timeout_s: float = param(30.0, ge=0.0)
    # issue 12 part 4: who flies which slot. hungarian: the assignment of the listed slots to the
    # vehicles that minimises the summed squared staging-to-slot distance (the leader keeps its
    # own); as_listed: each vehicle flies its own ``slot``
    assign: Literal["hungarian", "as_listed"] = "hungarian"
    # issue 12 part 3: formations that fit the bore (swarmgcs.core.fit). Slots are kept within
    # R − r_uav − δ − fit_clearance_m of the centreline over the stretch from fit_behind (the
    # formation's longest possible tail) to fit_lookahead_m ahead of the leader, tapering by at
    # most fit_taper m per m; where that leaves less than min_separation_m between vehicles in
    # the cross-section, slots spread along the tunnel axis, at most fit_taper m per m too.
    fit: bool = True  # false: the article's σ alone (for comparison)
    min_separation_m: float = param(2.4, gt=0.0)
    fit_clearance_m: float = param(1.7, ge=0.0)
    fit_lookahead_m: float = param(10.0, ge=0.0)
    fit_taper: float = param(0.2, gt=0.0)


@dataclass(frozen=True)
class LeaderConfig:
    cruise_speed_mps: float = param(1.5, gt=0.0)
    accel_mps2: float = param(0.5, gt=0.0)


@dataclass(frozen=True)
class FlyToConfig:
    """Point-to-point flight (staging, the finish): the reference's limits (issue 11, item 5;
    swarmgcs.core.reference). Not in the article, whose swarm starts in formation."""

    # Reason: the leader's cruise speed (leader.cruise_speed_mps): the vehicles fly no faster
    # from point to point than through the tunnel, speeds at which the tracking law and the
    # plants are known to settle (ArduPilot's fit: drag 0.43 m/s² there, far inside its tilt).
    speed_mps: float = param(1.5, gt=0.0)
    # Reason: the leader's ramp (leader.accel_mps2): 3 s to cruise, far inside a_max and the
    # 5 m/s³ jerk limit of ArduPilot's open-loop acceleration (0.1 s to reach 0.5 m/s²).
    accel_mps2: float = param(0.5, gt=0.0)


@dataclass(frozen=True)
class TriggerConfig:
    delta_base_m: float = param(0.5, gt=0.0)  # Table 1 δ_base
    delta_max_m: float = param(3.0, gt=0.0)  # Table 1 δ_max
    delta_min_m: float = param(0.15, gt=0.0)  # Table 1 δ_min
    alpha_inc: float = param(0.04, ge=0.0)  # Table 1 α_inc
    alpha_dec: float = param(0.25, ge=0.0, le=1.0)  # Table 1 α_dec
    cooldown_s: float = param(0.6, ge=0.0)  # Table 1 T_cool
    window: int = param(10, ge=1)  # Table 1 W
    beta_per_m: float = param(1.0, ge=0.0)  # §2.3.6 β
    c_g: float = param(1.0, ge=0.0)  # §2.3.6 c_g
    c_t: float = param(0.5, ge=0.0, le=1.0)  # §2.3.6 c_t

    def __post_init__(self) -> None:
        if not self.delta_min_m <= self.delta_base_m <= self.delta_max_m:
            raise ValueError("delta_base_m: must lie between delta_min_m and delta_max_m")


@dataclass(frozen=True)
class ImpulseConfig:
    k_base: float = param(6.5, ge=0.0)  # Table 1 k_base (m/s² per unit direction)
    c_e_per_m: float = param(0.5, ge=0.0)  # §2.3.7 c_e
    c_o: float = param(1.0, ge=0.0)  # §2.3.7 c_o
    d_ref_m: float = param(3.0, gt=0.0)  # §2.3.7 d_ref


@dataclass(frozen=True)
class GainsConfig:
    k_p: float = param(2.0, ge=0.0)  # Table 1 (1/s²)
    k_d: float = param(1.5, ge=0.0)  # Table 1 k_v (1/s)
    k_i: float = param(0.15, ge=0.0)  # Table 1 (1/s³)
    k_f: float = param(0.6, ge=0.0)  # Table 1 optical-flow gain
    k_c: float = param(0.0, ge=0.0)  # §2.3.8 consensus gain
    i_max_ms: float = param(2.0, gt=0.0)  # §2.3.8 I_max (m·s)
    c_v_s2pm2: float = param(0.5, ge=0.0)  # §2.3.8 c_v (s²/m²)
    # issue 11: the position error the between-trigger law acts on is clipped to this norm (m);
    # 0 keeps the article's linear law
    e_max_m: float = param(0.0, ge=0.0)
    # §2.3.8/§2.3.9 print k_d·(−v); the spec's Choice damps the velocity error (docs/decisions.md)
    damping: Literal["velocity_error", "absolute"] = "velocity_error"


@dataclass(frozen=True)
class TerminalConfig:
    d_term_m: float = param(0.3, ge=0.0)  # §2.3.9 d_term
    k_t0: float = param(2.0, ge=0.0)  # §2.3.9 (1/s²)
    k_t1: float = param(0.1, ge=0.0)  # §2.3.9 (m/s²)
    k_b0: float = param(1.5, ge=0.0)  # §2.3.9 (1/s)
    k_b1: float = param(0.5, ge=0.0)  # §2.3.9 (1/s)
    sigma_m: float = param(0.3, gt=0.0)  # §2.3.9 σ
    c_d_per_s: float = param(2.0, gt=0.0)  # §2.3.9 c_d
    epsilon_m: float = param(0.05, gt=0.0)  # §2.3.9 ε


@dataclass(frozen=True)
class ConsensusConfig:
    w1: float = param(1.0, ge=0.0)  # §2.3.8 w1
    w2: float = param(0.5, ge=0.0)  # §2.3.8 w2
    # issue 13: in `sim` the neighbours' states reach a vehicle through the §3.3.2 radio model
    # (the `communication` section: range, loss, delay, topology period); false: the true states
    comm_model: bool = True
    # issue 13 test knob: the leader stops transmitting once its reference has covered this
    # fraction of its path (0.5: mid-tunnel); None: it never does
    leader_silent_at: float | None = param(None, ge=0.0, le=1.0)


@dataclass(frozen=True)
class TransmissionConfig:
    policy: Literal["event", "periodic"] = "event"
    command_tolerance_mps2: float = param(0.6, ge=0.0)
    # Send when the velocity the held setpoint has cost since it was sent, ∫(command − held) dt,
    # exceeds this (m/s); 0 turns the rule off.
    deficit_tolerance_mps: float = param(0.0, ge=0.0)
    # Send the command extrapolated this far ahead along its trend (s); 0 sends it as it is.
    lead_s: float = param(0.0, ge=0.0, le=1.0)
    # Time constant of the low-pass on the command's trend that lead_s extrapolates (s).
    lead_filter_s: float = param(0.0, ge=0.0, le=1.0)
    keepalive_s: float = param(0.4, gt=0.0)


@dataclass(frozen=True)
class CommunicationConfig:
    range_m: float = param(20.0, gt=0.0)  # Table 1
    loss: float = param(0.15, ge=0.0, lt=1.0)  # Table 1
    delay_base_s: float = param(0.01, ge=0.0)  # Table 1, §3.3.2 τ_base
    topology_period_s: float = param(10.0, gt=0.0)  # Table 1
    # §3.3.2 delay model τ = τ_base + α·d/r_comm + β·ξ (+ γ·exp(−δ_w·d_wall)·sin(2π f_osc d) enhanced)
    delay_model: Literal["basic", "enhanced"] = "basic"  # §3.3.2
    delay_distance_s: float = param(0.01, ge=0.0)  # §3.3.2 α (unstated)
    delay_jitter_s: float = param(0.005, ge=0.0)  # §3.3.2 β (unstated)
    delay_wall_s: float = param(0.005, ge=0.0)  # §3.3.2 γ (unstated)
    wall_decay_per_m: float = param(0.5, ge=0.0)  # §3.3.2 δ_w (unstated)
    osc_per_m: float = param(0.25, ge=0.0)  # §3.3.2 f_osc (unstated)
    keep_connected: bool = True  # relay the shortest inter-component links when range splits the swarm


@dataclass(frozen=True)
class BusConfig:
    """The consensus bus (issue 6): swarm name, receiver staleness, Zenoh endpoints."""

    swarm: str = "tunnel"  # key chunk: swarmgcs/<swarm>/uav/<id>/state
    stale_s: float = param(0.5, gt=0.0)  # a neighbour sample older than this is not used
    listen_endpoints: tuple[str, ...] = ("tcp/127.0.0.1:0",)  # loopback only unless configured
    connect_endpoints: tuple[str, ...] = ()  # peers or a router, e.g. tcp/HOST:7447

    def __post_init__(self) -> None:
        if not self.swarm or not all(c.isascii() and (c.isalnum() or c in "-_") for c in self.swarm):
            raise ValueError("swarm: use letters, digits, '-' and '_' only")


@dataclass(frozen=True)
class MavlinkSigningConfig:
    """MAVLink 2 signing (issue 15): the key *file*, never the key, so a mission can be shared."""

    key_file: str = ""  # a file holding the passphrase, relative to the mission file; "" = unsigned
    require_signed: bool = False  # drop unsigned or badly signed incoming packets (else count them)
    provision: bool = False  # send each vehicle the key (SETUP_SIGNING) after its first heartbeat


@dataclass(frozen=True)
class PerceptionConfig:
    r_sense_m: float = param(25.0, gt=0.0)  # Table 1
    r_blind_m: float = param(3.0, ge=0.0)  # Table 1
    fov_deg: float = param(270.0, gt=0.0, le=360.0)  # Table 1
    sectors: int = param(8, ge=1)  # Table 1
    # Frames a second; the avoidance field is refreshed per frame and held between (issue 3).
    rate_hz: float = param(50.0, gt=0.0, le=1000.0)

    def __post_init__(self) -> None:
        if self.r_blind_m >= self.r_sense_m:
            raise ValueError("r_blind_m: must be smaller than r_sense_m")


@dataclass(frozen=True)
class AvoidanceConfig:
    """Perception extras, avoidance field and blending (§2.4.1–2.4.4, §2.5.2–2.5.3; issue 3).

    The article gives none of these except where marked; missions/tunnel.yaml says why each
    default was chosen (training seeds 0–999; docs/decisions.md, "Perception and avoidance").
    ``k_OF`` is ``gains.k_f`` (Table 1's optical-flow gain).
    """

    enabled: bool = True
    # §2.4.1 perception (shell, FOV and sector count are in ``perception``)
    alpha_d_per_m: float = param(0.35, ge=0.0)  # §2.4.1 α_d
    w_ref_m: float = param(3.5, gt=0.0)  # §2.4.1 "priority sphere ≈ 3.5 m"
    gamma_occ: float = param(0.95, ge=0.0, le=1.0)
    sector_weights: tuple[float, ...] = ()  # () = the §2.4.1 profile
    # §2.4.2 emergency repulsion and rotational field
    r_safe_m: float = param(6.0, gt=0.0)
    kappa_r_mps2: float = param(20.0, ge=0.0)
    repulsion_form: Literal["linear", "inverse"] = "linear"
    rotation: Literal["tangential", "printed"] = "tangential"
    # whose velocity T turns about another vehicle: "relative" (v_i − v_j) or the printed "own" v_i
    rotation_velocity: Literal["relative", "own"] = "relative"
    kappa_t_mps2: float = param(4.0, ge=0.0)
    r_rot_m: float = param(3.0, gt=0.0)
    # §2.4.3 wall, look-ahead, local minimum
    kappa_w_mps2: float = param(6.0, ge=0.0)
    eta_wall: float = param(4.0, gt=0.0)
    kappa_g_mps2: float = param(0.5, ge=0.0)
    lookahead_m: float = param(10.0, ge=0.0)
    lookahead_lane: bool = True
    lambda_th: float = param(0.8, ge=-1.0, le=1.0)
    mu_local: float = param(2.0, ge=1.0)
    # §2.4.4 hybrid weights for (R, T, W, G, C)
    alpha_base: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 0.5)
    env_gain: tuple[float, float, float, float, float] = (0.3, 0.3, 0.3, 0.0, 0.3)
    env_length_m: float = param(5.0, gt=0.0)
    task_gain: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, -1.0, 0.0)
    # §2.5.2 blending, §2.5.3 density rule
    rho_min: float = param(0.05, ge=0.0, le=1.0)
    lambda_obs_m2: float = param(4.5, ge=0.0)
    lambda_wall_m2: float = param(4.0, ge=0.0)
    c_density: float = param(0.3, ge=0.0)
    # Issue 12: where the fitted formation puts a slot nearer the wall than this, the wall terms
    # (W, its weight, the blend's λ_wall term) read the vehicle's wall distance stretched by
    # slot_wall_m / (the slot's own wall distance), so a vehicle on its slot feels the wall as at
    # slot_wall_m and the full wall field still acts at the wall. 5 m: the blend then leaves
    # ρ_form ≥ 0.85 on the slot (φ = 1 − exp(−4/25)). 0: the article's field alone.
    slot_wall_m: float = param(5.0, ge=0.0)
    # Transmission: send at once when avoidance dominates and the command moved this far.
    urgent_rho: float = param(0.5, ge=0.0, le=1.0)
    urgent_tolerance_mps2: float = param(0.3, ge=0.0)


@dataclass(frozen=True)
class AutopilotConfig:
    """How the ground station drives real autopilots (``swarmgcs fly``)."""

    personality: Literal["px4", "ardupilot"] = "px4"  # the emulated autopilot when no URL is given
    setpoint_timeout_s: float = param(1.0, gt=0.0, le=10.0)  # PX4 COM_OF_LOSS_T / ArduPilot GUID_TIMEOUT
    on_setpoint_loss: Literal["hold", "land"] = "hold"  # PX4 COM_OBL_RC_ACT 5 / 4
    ardupilot_raw_accel: bool = True  # GUID_OPTIONS bits 4, 5: fly accelerations without re-stabilising
    finish: Literal["land", "hold"] = "land"  # after the goal
    connect_timeout_s: float = param(15.0, gt=0.0)
    preflight_timeout_s: float = param(90.0, gt=0.0)
    takeoff_timeout_s: float = param(60.0, gt=0.0)
    land_timeout_s: float = param(120.0, gt=0.0)
    telemetry_stale_s: float = param(0.5, gt=0.0)  # issue 5: flagged within 0.5 s


@dataclass(frozen=True)
class LinkFaultConfig:
    """Faults on one vehicle's link in the emulator (issue 4 §6); every field optional."""

    vehicle: int | None = param(None, ge=1, le=255)  # None: every vehicle
    link: int | None = param(None, ge=0, le=1)  # 0 offboard / SERIAL0, 1 GCS / second link; None: both
    direction: Literal["up", "down", "both"] = "both"  # up: ground station → vehicle
    loss: float = param(0.0, ge=0.0, le=1.0)  # probability a datagram / chunk is dropped
    latency_s: float = param(0.0, ge=0.0, le=10.0)  # added delay (sim s)
    outages_s: tuple[tuple[float, float], ...] = ()  # (start, end) windows of sim time, nothing passes


@dataclass(frozen=True)
class FailureConfig:
    vehicle: int = param(ge=1, le=255)
    at_s: float = param(ge=0.0)  # sim time since the emulator started
    kind: Literal["motor", "power"] = "motor"  # motor: falls, keeps talking; power: falls silent


@dataclass(frozen=True)
class EmulatorFaultsConfig:
    seed: int = param(0, ge=0)  # seeds the loss draws
    links: tuple[LinkFaultConfig, ...] = ()
    failures: tuple[FailureConfig, ...] = ()


@dataclass(frozen=True)
class EmulatorConfig:
    """What the built-in emulator (``sitl_bridge``) does beyond the autopilots' behaviour."""

    faults: EmulatorFaultsConfig = EmulatorFaultsConfig()


@dataclass(frozen=True)
class ObserverConfig:
    """The disturbance observer (issue 11; swarmgcs.core.observer): drag, bias and wind
    estimated from telemetry and the held setpoints, and compensated in every setpoint."""

    enabled: bool = True
    bandwidth_rad_s: float = param(2.0, gt=0.0)
    damping: float = param(1.0, gt=0.0)
    model_delay_s: float = param(0.1, ge=0.0, le=1.0)
    model_tau_s: float = param(0.08, ge=0.0, le=1.0)
    max_mps2: float = param(5.0, gt=0.0)
    # What share of d̂ each setpoint compensates: `full` (issue 11), or `formation`: ρ_form's
    # share, so where avoidance dominates the plant's own drag still damps it (issue 12).
    compensate: Literal["full", "formation"] = "formation"


@dataclass(frozen=True)
class PlantConfig:
    """The plant ``sim``, ``bench`` and the emulator fly (issue 11; swarmgcs.core.plant_models)."""

    # auto: the fit of the autopilot flown (autopilot.personality; for ArduPilot the GUID_OPTIONS
    # swarmgcs sets); ideal: the article's point mass (§2.1) with the mission's limits.
    model: Literal["auto", "ideal", "px4_sih", "ardupilot", "ardupilot_guided"] = "auto"
    wind_mps: Vec3 = (0.0, 0.0, 0.0)  # steady wind (mission frame); the plant's drag feels it
    # Physics step: the emulator's 100 Hz, so the delays resolve to 10 ms (the fits' grid).
    step_s: float = param(0.01, gt=0.0, le=0.1)


@dataclass(frozen=True)
class SafetyConfig:
    """The safety filter (issue 12; swarmgcs.core.safety): barrier constraints on every command
    for the walls, the obstacles and every pair of vehicles."""

    enabled: bool = True
    margin_m: float = param(0.6, ge=0.0)  # clearance kept beyond contact (missions/tunnel.yaml)
    brake_fraction: float = param(0.5, gt=0.0, le=1.0)  # a_b as a share of the command limit
    gamma_per_s: float = param(2.0, gt=0.0)  # γ of ḣ ≥ −γ·h
    lag_s: float | None = param(None, ge=0.0, le=5.0)  # None: the plant's (delay, lag, jerk ramp)
    max_constraints: int = param(4, ge=1, le=64)  # the tightest constraints kept per vehicle
    sweeps: int = param(12, ge=1, le=1000)  # Dykstra sweeps of the projection
    hold_tolerance_mps2: float = param(0.05, ge=0.0)  # a held setpoint this far off a bound is resent
    mouth_m: float = param(5.0, ge=0.0)  # the bore's wall counts this far before its entrance


#: The autopilots' default maximum tilt (deg): PX4 MPC_TILTMAX_AIR 45 (px4-sih-1.16/meta.json),
#: ArduPilot ANGLE_MAX 3000 cdeg (arducopter-4.7-dev/meta.json).
_DEFAULT_TILT_DEG = {"px4": 45.0, "ardupilot": 30.0}


@dataclass(frozen=True)
class Mission:
    """A whole mission file. Build the world with :meth:`build_world`."""

    name: str
    origin: OriginConfig
    vehicles: tuple[VehicleConfig, ...]
    seed: int = param(42, ge=0)  # obstacle seed when none is given (the article's figures use 42)
    control: ControlConfig = ControlConfig()
    tunnel: TunnelConfig = TunnelConfig()
    obstacles: ObstaclesConfig = ObstaclesConfig()
    limits: LimitsConfig = LimitsConfig()
    formation: FormationConfig = FormationConfig()
    leader: LeaderConfig = LeaderConfig()
    fly_to: FlyToConfig = FlyToConfig()
    trigger: TriggerConfig = TriggerConfig()
    impulse: ImpulseConfig = ImpulseConfig()
    gains: GainsConfig = GainsConfig()
    terminal: TerminalConfig = TerminalConfig()
    consensus: ConsensusConfig = ConsensusConfig()
    transmission: TransmissionConfig = TransmissionConfig()
    communication: CommunicationConfig = CommunicationConfig()
    bus: BusConfig = BusConfig()
    signing: MavlinkSigningConfig = MavlinkSigningConfig()
    perception: PerceptionConfig = PerceptionConfig()
    avoidance: AvoidanceConfig = AvoidanceConfig()
    autopilot: AutopilotConfig = AutopilotConfig()
    emulator: EmulatorConfig = EmulatorConfig()
    plant: PlantConfig = PlantConfig()
    observer: ObserverConfig = ObserverConfig()
    safety: SafetyConfig = SafetyConfig()

    def __post_init__(self) -> None:
        ids = [v.id for v in self.vehicles]
        if not ids:
            raise ValueError("vehicles: must list at least one vehicle")
        if len(set(ids)) != len(ids):
            raise ValueError("vehicles: ids must be unique")
        if self.formation.leader_id not in ids:
            raise ValueError(f"formation.leader_id: {self.formation.leader_id} is not a vehicle id")
        if any(abs(c) > 0 for c in self.leader_vehicle.slot):
            raise ValueError("vehicles: the leader's slot must be [0, 0, 0]")
        ticks = self.control.rate_hz / self.perception.rate_hz
        if ticks < 1.0 - 1e-9 or abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(
                f"perception.rate_hz: {self.perception.rate_hz:g} must divide control.rate_hz "
                f"({self.control.rate_hz:g}) into a whole number of control ticks per frame"
            )

        steps = self.dt_s / self.plant.step_s
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"plant.step_s: {self.plant.step_s:g} must divide the control period "
                f"({self.dt_s:g} s) into whole physics steps"
            )

    def plant_name(self, personality: str | None = None) -> str:
        """The plant's name: ``plant.model``, or for ``auto`` the fit of ``personality``
        (default ``autopilot.personality``)."""
        if self.plant.model != "auto":
            return self.plant.model
        if (personality or self.autopilot.personality) == "px4":
            return "px4_sih"
        return "ardupilot" if self.autopilot.ardupilot_raw_accel else "ardupilot_guided"

    def for_autopilot(self, autopilot: str | None, tilt_deg: float | None = None) -> Mission:
        """This mission with its command limit for vehicles of ``autopilot`` (``px4``,
        ``ardupilot``; None: the ideal plant): ``a_max`` capped at ``tilt_fraction·g·tan(tilt)``,
        what the vehicle can turn into horizontal acceleration (issue 11). ``tilt_deg``: the
        vehicles' own maximum tilt as read from them; else ``limits.tilt_max_deg``, else the
        autopilot's default."""
        if autopilot is None:
            return self
        import dataclasses
        import math

        lim = self.limits
        tilt = tilt_deg or lim.tilt_max_deg or _DEFAULT_TILT_DEG[autopilot]
        cap = lim.tilt_fraction * 9.80665 * math.tan(math.radians(tilt))
        if cap >= lim.a_max_mps2:
            return self
        return dataclasses.replace(self, limits=dataclasses.replace(lim, a_max_mps2=cap))

    @property
    def physics_steps(self) -> int:
        """Plant steps per control tick."""
        return int(round(self.dt_s / self.plant.step_s))

    @property
    def perception_frame_ticks(self) -> int:
        """Control ticks per perception frame (the avoidance field is held between frames)."""
        return int(round(self.control.rate_hz / self.perception.rate_hz))

    @property
    def leader_index(self) -> int:
        return [v.id for v in self.vehicles].index(self.formation.leader_id)

    @property
    def leader_vehicle(self) -> VehicleConfig:
        return self.vehicles[self.leader_index]

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control.rate_hz

    def build_world(self, seed: int | None = None) -> World:
        """The tunnel and the obstacles placed by ``seed`` (default: the mission's)."""
        from swarmgcs.world.obstacles import ObstacleBand, generate_obstacles
        from swarmgcs.world.tunnel import Tunnel, TunnelGeometry
        from swarmgcs.world.world import World

        t = self.tunnel
        tunnel: TunnelGeometry
        if t.mesh is not None:
            from swarmgcs.world.mesh_tunnel import tunnel_from_mesh

            tunnel = tunnel_from_mesh(t.mesh, self.limits.uav_radius_m)
        else:
            tunnel = Tunnel(
                t.start_m,
                t.end_m,
                t.bend_m,
                t.base_radius_m,
                t.radius_variation,
                t.min_radius_m,
                t.mesh_path_points,
                t.mesh_segments,
            )
        o = self.obstacles
        bands = tuple(ObstacleBand(b.count, b.from_m, b.to_m) for b in o.bands)
        obstacles = generate_obstacles(
            tunnel,
            bands,
            o.radius_m,
            o.radial_fraction_max,
            o.min_spacing_m,
            self.seed if seed is None else seed,
        )
        return World(tunnel, obstacles, self.limits.uav_radius_m)
