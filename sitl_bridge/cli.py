"""``sitl-bridge`` / ``python -m sitl_bridge``: run N emulated vehicles until interrupted.

Examples::

    sitl-bridge --count 5 --personality px4 --speedup 10
    sitl-bridge --mission missions/tunnel.yaml --personality ardupilot
    sitl-bridge --count 2 --link-fault loss=0.2,vehicle=1,dir=up --fail 2@30:motor
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
from dataclasses import replace

from .config import (
    BridgeConfig,
    DynamicsConfig,
    FaultConfig,
    LinkFault,
    LinkFaultRule,
    PortPlan,
    TimingConfig,
    VehicleFailure,
)


def _vec(text: str) -> tuple[float, float, float]:
    parts = [float(x) for x in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected x,y,z, got {text!r}")
    return (parts[0], parts[1], parts[2])


def parse_link_fault(text: str) -> LinkFaultRule:
    """``loss=0.2,latency_s=0.05,outage=10-15,vehicle=1,link=0,dir=up`` (all optional)."""
    kw: dict[str, str] = {}
    for item in text.split(","):
        if "=" not in item:
            raise argparse.ArgumentTypeError(f"expected key=value in {text!r}")
        k, v = item.split("=", 1)
        kw[k.strip()] = v.strip()
    outages = []
    for w in kw.pop("outage", "").split(";") if "outage" in kw else []:
        a, b = w.split("-")
        outages.append((float(a), float(b)))
    fault = LinkFault(float(kw.pop("loss", 0.0)), float(kw.pop("latency_s", 0.0)), tuple(outages))
    vehicle = int(kw.pop("vehicle")) if "vehicle" in kw else None
    link = int(kw.pop("link")) if "link" in kw else None
    direction = kw.pop("dir", "both")
    if kw or direction not in ("up", "down", "both"):
        raise argparse.ArgumentTypeError(f"unknown keys or direction in {text!r}")
    return LinkFaultRule(fault, vehicle, link, direction)  # type: ignore[arg-type]


def parse_failure(text: str) -> VehicleFailure:
    """``VEHICLE@AT_S[:motor|power]``."""
    who, _, rest = text.partition("@")
    at, _, kind = rest.partition(":")
    if kind not in ("", "motor", "power"):
        raise argparse.ArgumentTypeError(f"failure kind must be motor or power, got {kind!r}")
    return VehicleFailure(int(who), float(at), kind or "motor")  # type: ignore[arg-type]


def _ports(args: argparse.Namespace) -> PortPlan:
    ports = PortPlan(offset=args.port_offset, one_port=args.one_port)
    if args.px4_gcs_port is not None:  # an absolute port: take the offset back out
        ports = replace(ports, px4_gcs_remote=args.px4_gcs_port - args.port_offset)
    return ports


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sitl-bridge",
        description="MAVLink vehicle emulator (identified PX4 / ArduPilot plants) "
        "that clients take for PX4 or ArduPilot SITL (loopback only).",
    )
    ap.add_argument("--count", type=int, default=None, help="number of vehicles (default 1, or the mission's)")
    ap.add_argument("--personality", choices=("px4", "ardupilot"), default=None)
    ap.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second")
    ap.add_argument("--mission", help="swarmgcs mission YAML: homes, origin, limits, tunnel and obstacles")
    ap.add_argument("--seed", type=int, default=None, help="obstacle seed (mission) and noise seed")
    ap.add_argument(
        "--spawn",
        type=_vec,
        action="append",
        default=None,
        metavar="X,Y,Z",
        help="mission-frame home of the next vehicle (repeat once per vehicle)",
    )
    ap.add_argument("--port-offset", type=int, default=0, help="shift every port (avoid a real SITL)")
    ap.add_argument(
        "--px4-gcs-port",
        type=int,
        default=None,
        metavar="PORT",
        help="PX4: where every instance's GCS link sends (default 14550 + offset, as PX4 SITL; "
        "past 10 instances PX4's own scheme puts instance 10's offboard link there)",
    )
    ap.add_argument(
        "--lockstep",
        action="store_true",
        help="virtual time: physics advances only as far as the clients on the lock-step port "
        "(TCP 4560 + offset) granted; runs free at --speedup once they have all gone",
    )
    ap.add_argument(
        "--lockstep-clients",
        type=int,
        default=1,
        metavar="N",
        help="with --lockstep: time holds at 0 until N clients said hello (default 1)",
    )
    ap.add_argument("--telemetry-rate-hz", type=float, default=50.0)
    ap.add_argument(
        "--plant",
        choices=("ideal", "px4_sih", "ardupilot", "ardupilot_guided"),
        default=None,
        help="vehicle plant (default: the mission's, else each autopilot's identified fit; ideal = the point mass)",
    )
    ap.add_argument(
        "--wind",
        type=_vec,
        default=None,
        metavar="X,Y,Z",
        help="steady wind, m/s, mission frame (default: the mission's, else none)",
    )
    ap.add_argument("--noise-m", type=float, default=0.0, help="position-estimate noise σ, m")
    ap.add_argument("--ekf-origin-delay-s", type=float, default=None)
    ap.add_argument("--land-disarm-delay-s", type=float, default=None)
    ap.add_argument("--no-wait-for-client", action="store_true", help="ArduPilot: start without a client")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument(
        "--parent-pid",
        type=int,
        default=None,
        help="the ground station that started this emulator (swarmgcs fly passes its own): once it is "
        "gone without stopping us (SIGKILL), fly on until every vehicle is disarmed, then exit",
    )
    ap.add_argument(
        "--link-fault",
        type=parse_link_fault,
        action="append",
        default=[],
        metavar="loss=P,latency_s=S,outage=A-B,vehicle=N,link=0|1,dir=up|down|both",
    )
    ap.add_argument(
        "--one-port",
        action="store_true",
        help="every vehicle's primary link on one port (px4: UDP 14540, ardupilot: TCP 5760, "
        "+offset), told apart by system id, as mavlink-router or a mesh radio presents a swarm",
    )
    ap.add_argument("--fail", type=parse_failure, action="append", default=[], metavar="VEHICLE@AT_S[:KIND]")
    return ap


def config_from_args(args: argparse.Namespace) -> BridgeConfig:
    params = []
    for item in args.param:
        name, _, value = item.partition("=")
        params.append((name, float(value)))
    seed = args.seed if args.seed is not None else 0
    cfg = BridgeConfig(
        count=args.count or (len(args.spawn) if args.spawn else 1),
        personality=args.personality or "px4",
        speedup=args.speedup,
        homes_m=tuple(args.spawn) if args.spawn else None,
        telemetry_rate_hz=args.telemetry_rate_hz,
        dynamics=DynamicsConfig(
            plant=args.plant,
            wind_mps=args.wind or (0.0, 0.0, 0.0),
            position_noise_m=args.noise_m,
            seed=seed,
        ),
        timing=TimingConfig(
            args.ekf_origin_delay_s,
            args.land_disarm_delay_s,
            False if args.no_wait_for_client else None,
        ),
        faults=FaultConfig(tuple(args.link_fault), tuple(args.fail), seed),
        ports=_ports(args),
        params=tuple(params),
        lockstep=args.lockstep,
        lockstep_clients=args.lockstep_clients,
    )
    if args.mission:
        from swarmgcs.mission import load_mission

        from .mission_config import config_from_mission

        mission = load_mission(args.mission)
        cfg = config_from_mission(
            mission,
            replace(cfg, homes_m=None, count=1),
            seed=args.seed,
            personality=args.personality,
        )
        # The command line's plant and wind win over the mission's.
        cfg = replace(
            cfg,
            dynamics=replace(
                cfg.dynamics,
                plant=args.plant or cfg.dynamics.plant,
                wind_mps=args.wind if args.wind is not None else cfg.dynamics.wind_mps,
            ),
        )
        if args.count is not None and args.count != cfg.count:
            raise SystemExit(f"sitl-bridge: --count {args.count} but the mission has {cfg.count} vehicles")
    return cfg


#: An orphaned emulator (its ``--parent-pid`` gone) exits after this many wall s even if a vehicle
#: never disarms (the default loss action holds in the air): every failsafe acts within the
#: setpoint timeout (1-3 s) and a minute lets a watcher (a monitor, a forwarded GCS) see it.
ORPHAN_LINGER_WALL_S = 60.0
#: How often (wall s) the emulator looks at its parent and at its slip: a parent gone is noticed
#: within a second, well inside every failsafe timeout the vehicles then act on.
_POLL_WALL_S = 1.0


async def _serve(cfg: BridgeConfig, parent_pid: int | None = None) -> None:
    """Run until SIGINT or SIGTERM (how a parent process such as ``swarmgcs fly`` stops it), or,
    with ``parent_pid``, until that process has gone and every vehicle has disarmed: a ground
    station killed outright (SIGKILL) cannot stop its emulator, whose vehicles must then live out
    their failsafes (the emulator's time runs free once no lock-step client is left) and not
    leave the process behind for ever."""
    import signal

    from .bridge import Bridge

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # not on this platform / thread
            pass
    bridge = Bridge(cfg)
    await bridge.start()
    print(
        f"sitl-bridge: {cfg.count} x {cfg.personality} at speedup {cfg.speedup:g}",
        file=sys.stderr,
        flush=True,
    )
    for i, url in enumerate(bridge.urls()):
        print(f"  vehicle {i + 1}: {url}", file=sys.stderr, flush=True)
    if cfg.lockstep:
        print(
            f"  lock-step time server: tcp:127.0.0.1:{cfg.ports.lockstep_port()}, "
            f"holding time until {cfg.lockstep_clients} client(s) said hello",
            file=sys.stderr,
            flush=True,
        )
    reported = 0.0
    orphaned_at: float | None = None
    try:
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), timeout=_POLL_WALL_S)
            except TimeoutError:
                pass
            if parent_pid is not None and orphaned_at is None and os.getppid() != parent_pid:
                orphaned_at = loop.time()
                print(
                    f"sitl-bridge: the ground station (pid {parent_pid}) is gone; flying on until every "
                    f"vehicle is disarmed (at most {ORPHAN_LINGER_WALL_S:g} wall s)",
                    file=sys.stderr,
                    flush=True,
                )
            if orphaned_at is not None and (
                not any(v.armed for v in bridge.vehicles) or loop.time() - orphaned_at > ORPHAN_LINGER_WALL_S
            ):
                break
            if bridge.slip_wall_s > reported + 1e-3:
                reported = bridge.slip_wall_s
                # Not fatal: the clock slows down instead of skipping physics (a lock-stepped
                # client never sees this; a real-time one sees its vehicles' time slip).
                print(
                    f"sitl-bridge: host too slow: sim time has fallen {reported:.2f} wall s behind "
                    f"(sim {bridge.now_s:.1f} s); running slower than speedup {cfg.speedup:g}",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        await bridge.stop()
        print(f"sitl-bridge: stopped at sim {bridge.now_s:.1f} s", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from swarmgcs.errors import SwarmgcsError

    try:
        cfg = config_from_args(args)
    except (ValueError, OSError, SwarmgcsError) as exc:
        print(f"sitl-bridge: {exc}", file=sys.stderr)
        return 2
    try:
        asyncio.run(_serve(cfg, args.parent_pid))
    except KeyboardInterrupt:
        pass
    except OSError as exc:
        print(f"sitl-bridge: {exc}", file=sys.stderr)
        return 1
    return 0
