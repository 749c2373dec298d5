"""The ``swarmgcs`` command: parse, load the mission, hand over. Heavy imports are lazy."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from swarmgcs.errors import InfeasibleMission, SwarmgcsError, UsageError

#: `compare`'s seeds per batch. Reason: the batch's throughput against the single run climbs to
#: ~21× at 128 seeds and only to ~23× at 256 (tools/bench_batch_speed.py, session 10), while its
#: records grow with it: at 128 a worker holds ~1 GB for AETIPC, 2.7 GB for the baseline's 240 s.
COMPARE_BATCH = 128


def _seed_range(text: str) -> range:
    try:
        a, b = (int(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"--seeds: expected A:B (e.g. 10000:10100), got {text!r}") from None
    if a < 0 or b <= a:
        raise UsageError(f"--seeds: need 0 <= A < B, got {text!r}")
    return range(a, b)


def _speedup(text: str) -> float:
    """``--speedup K`` or ``max`` (infinite: the embedded emulator in lock step, unpaced)."""
    if text.strip().lower() in ("max", "inf"):
        return float("inf")
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or max, got {text!r}") from None


def _zenoh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--zenoh-listen",
        action="append",
        metavar="ENDPOINT",
        default=None,
        help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7448 (repeatable; replaces the "
        "mission's bus.listen_endpoints; wildcard addresses are refused)",
    )
    p.add_argument(
        "--zenoh-connect",
        action="append",
        metavar="ENDPOINT",
        default=None,
        help="Zenoh peer or router to connect to, e.g. tcp/HOST:7447 (repeatable; replaces the "
        "mission's bus.connect_endpoints)",
    )


def _signing_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        default=None,
        help="sign every MAVLink message with the key of the passphrase in FILE (one line; its SHA-256, "
        "as MAVProxy and QGroundControl derive it; default: the mission's signing.key_file)",
    )
    p.add_argument(
        "--require-signed",
        action="store_true",
        help="drop incoming packets that are unsigned, badly signed or replayed (counted in the events)",
    )
    p.add_argument(
        "--provision-signing",
        action="store_true",
        help="first send each vehicle the key (SETUP_SIGNING) and wait until it signs; over a trusted link only",
    )


def _signing(args: argparse.Namespace, mission: Any) -> Any:
    import time

    from swarmgcs.runtime.keyfile import signing_from

    return signing_from(
        mission, args.mission, args.signing_key, args.require_signed, args.provision_signing, time.time()
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="swarmgcs", description="Fly a multicopter swarm through a tunnel (AETIPC).")
    sub = ap.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("sim", help="fly a mission in the fast deterministic simulator")
    sim.add_argument("mission", type=Path)
    sim.add_argument(
        "--plant",
        choices=["auto", "ideal", "px4_sih", "ardupilot", "ardupilot_guided"],
        default=None,
        help="the plant flown (default: the mission's plant.model)",
    )
    sim.add_argument("--seed", type=int, default=None, help="obstacle seed (default: the mission's)")
    sim.add_argument(
        "--method",
        choices=["aetipc", "apf-astar"],
        default=None,
        help="the article's method or its APF-A* baseline (default: the mission's control.method)",
    )
    sim.add_argument(
        "--policy",
        choices=["event", "periodic"],
        default=None,
        help="setpoint transmission policy (default: the mission's)",
    )
    sim.add_argument("--out", type=Path, default=None, help="folder for metrics, trajectories and plots")
    sim.add_argument("--json", action="store_true", help="print the metrics as one JSON object on stdout")

    fly = sub.add_parser("fly", help="fly the mission over MAVLink (the built-in emulator when no URL is given)")
    fly.add_argument("mission", type=Path)
    fly.add_argument(
        "--method",
        choices=["aetipc", "apf-astar"],
        default=None,
        help="the article's method or its APF-A* baseline (default: the mission's control.method)",
    )
    fly.add_argument(
        "--plant",
        choices=["auto", "ideal", "px4_sih", "ardupilot", "ardupilot_guided"],
        default=None,
        help="the plant flown (default: the mission's plant.model)",
    )
    fly.add_argument(
        "--connect",
        action="append",
        metavar="URL",
        default=None,
        help="MAVLink URL of a vehicle, once per vehicle in mission order "
        "(udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, /dev/ttyX:BAUD); "
        "fewer URLs than vehicles: links several vehicles share (a mesh radio, mavlink-router), "
        "each vehicle matched by its vehicles[].sysid (default: its id)",
    )
    fly.add_argument(
        "--forward",
        action="append",
        metavar="URL",
        default=None,
        help="also send every vehicle's traffic to URL, e.g. udpout:127.0.0.1:14550 for "
        "QGroundControl (repeatable; what comes back is dropped unless --forward-commands)",
    )
    fly.add_argument(
        "--forward-commands",
        action="store_true",
        help="pass what the --forward targets send to the vehicles (routed by target_system)",
    )
    fly.add_argument(
        "--speedup",
        type=_speedup,
        default=1.0,
        help="run the emulator and the ground station K times faster, in lock step "
        "(max: as fast as they can; only with the embedded emulator)",
    )
    fly.add_argument("--personality", choices=["px4", "ardupilot"], default=None, help="the emulated autopilot")
    fly.add_argument("--seed", type=int, default=None, help="obstacle seed (as swarmgcs sim --seed)")
    fly.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<time>-<mission>)")
    fly.add_argument("--quiet", action="store_true", help="no live view")
    fly.add_argument("--json", action="store_true", help="print the metrics as one JSON object on stdout at the end")
    fly.add_argument("--port-offset", type=int, default=0, help="shift the embedded emulator's ports")
    fly.add_argument(
        "--lockstep",
        action="store_true",
        help="the --connect URLs are a sitl-bridge --lockstep started apart: grant its virtual time "
        "(its time server on 127.0.0.1, at its --port-offset, given here as --port-offset)",
    )
    _zenoh_args(fly)
    _signing_args(fly)
    fly.add_argument("--no-bus", action="store_true", help="do not publish the swarm's state on Zenoh")
    fly.add_argument(
        "--monitor",
        action="store_true",
        help="supervise agents (swarmgcs agent) without controlling: show the swarm from the bus; "
        "Ctrl+C or SIGTERM commands every vehicle to the safe stop",
    )

    ag = sub.add_parser(
        "agent",
        help="fly one vehicle of the mission alone (companion computer); "
        "the others' states and the leader's come from the Zenoh bus",
    )
    ag.add_argument("mission", type=Path)
    ag.add_argument(
        "--plant",
        choices=["auto", "ideal", "px4_sih", "ardupilot", "ardupilot_guided"],
        default=None,
        help="the plant flown (default: the mission's plant.model)",
    )
    ag.add_argument("--id", type=int, required=True, dest="vehicle_id", help="this vehicle's id (vehicles[].id)")
    ag.add_argument(
        "--connect",
        metavar="URL",
        default=None,
        help="this vehicle's MAVLink URL (default: the mission's, else the emulator's port for it)",
    )
    ag.add_argument("--speedup", type=float, default=1.0, help="match the emulator's --speedup")
    ag.add_argument(
        "--lockstep",
        action="store_true",
        help="grant the emulator's virtual time for this vehicle (sitl-bridge --lockstep --lockstep-clients N)",
    )
    ag.add_argument(
        "--personality",
        choices=["px4", "ardupilot"],
        default=None,
        help="the emulated autopilot whose ports to use when no URL is given",
    )
    ag.add_argument("--seed", type=int, default=None, help="obstacle seed (as the emulator's --seed)")
    ag.add_argument("--out", type=Path, default=None, help="run folder (default: runs/<time>-<mission>-uav<id>)")
    ag.add_argument("--quiet", action="store_true", help="no live view")
    ag.add_argument("--json", action="store_true", help="print the metrics as one JSON object on stdout at the end")
    ag.add_argument("--port-offset", type=int, default=0, help="the emulator's --port-offset")
    _zenoh_args(ag)
    _signing_args(ag)

    bench = sub.add_parser("bench", help="Monte Carlo over a range of seeds")
    bench.add_argument(
        "mission",
        type=Path,
        help="a mission file, a scenario family file (top-level key family:) or a folder of family files",
    )
    bench.add_argument(
        "--plant",
        choices=["auto", "ideal", "px4_sih", "ardupilot", "ardupilot_guided"],
        default=None,
        help="the plant flown (default: the mission's plant.model)",
    )
    bench.add_argument("--seeds", required=True, help="half-open range A:B")
    bench.add_argument(
        "--method",
        choices=["aetipc", "apf-astar"],
        default=None,
        help="the article's method or its APF-A* baseline (default: the mission's control.method)",
    )
    bench.add_argument("--policy", choices=["event", "periodic"], default=None)
    bench.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    bench.add_argument(
        "--batch",
        type=int,
        default=None,
        help="fly B seeds at a time through the batched simulator (the same figures; issue 13)",
    )
    bench.add_argument("--out", type=Path, default=None, help="folder for per-run metrics and the summary")
    bench.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")

    cmp_ = sub.add_parser(
        "compare", help="fly every seed with AETIPC and with the APF-A* baseline: the article's table"
    )
    cmp_.add_argument("mission", type=Path)
    cmp_.add_argument("--seeds", required=True, help="half-open range A:B")
    cmp_.add_argument(
        "--plant",
        choices=["auto", "ideal", "px4_sih", "ardupilot", "ardupilot_guided"],
        default=None,
        help="the plant flown (default: the mission's plant.model)",
    )
    cmp_.add_argument("--jobs", type=int, default=None, help="parallel processes (default: all cores)")
    cmp_.add_argument(
        "--batch",
        type=int,
        default=COMPARE_BATCH,
        help=f"seeds flown at a time through the batched simulator, each seed's flight the same "
        f"(default {COMPARE_BATCH}; 1: one at a time)",
    )
    cmp_.add_argument("--out", type=Path, required=True, help="folder for compare.json, compare.md, runs, figures")

    fam = sub.add_parser("family", help="write the mission a scenario family draws for a seed (issue 12)")
    fam.add_argument("family", type=Path, help="a family file (missions/families/*.yaml)")
    fam.add_argument("--seed", type=int, required=True, help="the seed (also the mission's obstacle seed)")
    fam.add_argument("--out", type=Path, default=None, help="mission file to write (default: print it)")
    fam.add_argument("--json", action="store_true", help="print the drawn parameters as one JSON object")
    return ap


def _load_mission(path: Path) -> Any:
    """``load_mission``, with a pointer to ``swarmgcs family`` when ``path`` is a family file."""
    from swarmgcs.errors import MissionError
    from swarmgcs.mission import load_mission

    try:
        return load_mission(path)
    except MissionError as exc:
        if exc.key_path == "family":
            raise MissionError(
                str(path),
                "family",
                f"a scenario family, not a mission: write one with `swarmgcs family {path} --seed S --out m.yaml`",
                exc.line,
            ) from None
        raise


def _with_method(mission: Any, method: str | None) -> Any:
    """The mission with ``--method`` applied (issue 13): ``aetipc`` or ``apf-astar``."""
    if method is None:
        return mission
    from dataclasses import replace

    return replace(mission, control=replace(mission.control, method=method.replace("-", "_")))


def _with_plant(mission: Any, plant: str | None) -> Any:
    """The mission with ``--plant`` applied (issue 11): sim, bench and the emulator fly it."""
    if plant is None:
        return mission
    from dataclasses import replace

    return replace(mission, plant=replace(mission.plant, model=plant))


def _refuse_infeasible(mission: Any, seed: int) -> None:
    """Raise :class:`InfeasibleMission` when the pre-flight check (issue 12) finds a reason the
    mission cannot fit its world with the obstacles of ``seed``; a feasible one flies as before."""
    from swarmgcs.mission.preflight import preflight

    reasons = preflight(mission, mission.build_world(seed))
    if reasons:
        raise InfeasibleMission(mission.name, seed, reasons)


def _progress_sim(t_s: float, limit_s: float) -> None:
    print(f"\rsim: t = {t_s:6.1f} s (limit {limit_s:.0f} s)", end="", file=sys.stderr, flush=True)


def _cmd_sim(args: argparse.Namespace) -> int:
    from swarmgcs.sim.simulator import simulate

    mission = _with_method(_with_plant(_load_mission(args.mission), args.plant), args.method)
    seed = mission.seed if args.seed is None else args.seed
    if seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {seed}")
    _refuse_infeasible(mission, seed)
    progress = _progress_sim if sys.stderr.isatty() else None
    result = simulate(mission, seed, args.policy, progress=progress)
    if progress:
        print(file=sys.stderr)
    metrics = dict(result.metrics)
    if args.out is not None:
        from swarmgcs.sim.plots import write_plots

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        result.trajectory.save(args.out)
        write_plots(result.trajectory, result.world, args.out)
        from swarmgcs.sim.avoidance_plots import write_avoidance_plots  # issue 3

        write_avoidance_plots(result, mission, args.out)
    if args.json:
        print(json.dumps(metrics))
    else:
        _print_summary(mission.name, seed, metrics, args.out)
    return 0


def _print_summary(name: str, seed: int, m: dict[str, Any], out: Path | None) -> None:
    c = m["collisions"]

    def f(x: float | None, unit: str = "") -> str:
        return "n/a" if x is None else f"{x:.3f}{unit}"

    lines = [
        f"mission {name}, seed {seed}: {'reached the goal' if m['reached_goal'] else 'did NOT reach the goal'}"
        f" in {m['mission_time_s']:.1f} s (form-up {f(m.get('formup_time_s'), ' s')})",
        f"  collisions: {c['total']} (obstacle {c['obstacle']}, wall {c['wall']}, uav {c['uav']})",
        f"  clearance: obstacle {f(m['min_obstacle_clearance_m'], ' m')}, wall {f(m['min_wall_clearance_m'], ' m')},"
        f" vehicles {f(m['min_uav_separation_m'], ' m')} apart at least",
        f"  formation error: E_form {f(m['formation_error_mean_m'], ' m')},"
        f" followers p50 {f(m['formation_error_p50_m'], ' m')},"
        f" p90 {f(m['formation_error_p90_m'], ' m')}",
        f"  stability: Lyapunov exponent {f(m['lyapunov_exponent'], ' 1/s')} (first 20 s "
        f"{f(m.get('lyapunov_exponent_initial'), ' 1/s')}), tau_c {f(m['convergence_time_s'], ' s')}",
        f"  control: {m['triggers']} triggers, {m['setpoints_sent']} setpoints,"
        f" {m['setpoint_rate_hz']:.2f} Hz per vehicle",
        f"  simulated in {m['wall_time_s']:.2f} s ({m['mission_time_s'] / max(m['wall_time_s'], 1e-9):.0f}x real time)",
    ]
    if out is not None:
        lines.append(
            f"  wrote {out}/ (metrics.json, trajectory.npz/.csv, flight_3d.png, formation_error.png, lyapunov.png)"
        )
    print("\n".join(lines))


def _families(path: Path) -> list[Any] | None:
    """The families ``bench`` runs: the family file's, or every family file in the folder (by
    name); None for a mission file."""
    from swarmgcs.mission.families import is_family_file, load_family

    if path.is_dir():
        files = [f for f in sorted(path.glob("*.yaml")) if is_family_file(f)]
        if not files:
            raise UsageError(f"{path}: no family files (*.yaml with a top-level family: key) in the folder")
        return [load_family(f) for f in files]
    return [load_family(path)] if is_family_file(path) else None


def _cmd_family(args: argparse.Namespace) -> int:
    from swarmgcs.mission.families import load_family, scenario
    from swarmgcs.mission.writer import mission_yaml, write_mission

    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    family = load_family(args.family)
    sc = scenario(family, args.seed)
    header = (
        f"Generated by swarmgcs family {args.family} --seed {args.seed} (issue 12): family {family.family},\n"
        f"base {family.base}. Every value below is the base mission's, or drawn (docs/decisions.md,\n"
        f'"Scenario families (issue 12 part 1)"):\n' + json.dumps(sc.params)
    )
    if args.out is not None:
        write_mission(sc.mission, args.out, header)
    elif not args.json:
        print(mission_yaml(sc.mission, header), end="")
    if args.json:
        print(json.dumps(sc.params))
    elif args.out is not None:
        p = sc.params
        print(
            f"wrote {args.out}: {sc.mission.name}, bore R {p['base_radius_m']} m, {p['length_m']} m long, "
            f"{p['obstacles']} obstacles, {p['shape']} of {p['vehicles']} at {p['spacing_m']} m"
            f"{'' if p['fits'] else ' (the formation does NOT fit the bore)'}"
        )
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from swarmgcs.sim.bench import run_bench, run_family_bench

    seeds = _seed_range(args.seeds)
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs: must be >= 1, got {args.jobs}")
    if args.batch is not None and args.batch < 1:
        raise UsageError(f"--batch: must be >= 1, got {args.batch}")
    families = _families(args.mission)
    if families is not None and args.batch is not None:
        raise UsageError("--batch: a family's seeds fly missions of their own; batch a mission file")
    mission = None
    if families is None:
        mission = _with_method(_with_plant(_load_mission(args.mission), args.plant), args.method)
    tty = sys.stderr.isatty()
    step = max(1, len(seeds) // 10)
    shown = [0]  # tenths printed (a batch finishes several runs at once)

    def progress(done: int, total: int) -> None:
        if tty:
            print(f"\rbench: {done}/{total} runs", end="" if done < total else "\n", file=sys.stderr, flush=True)
        elif done // step > shown[0] or done == total:
            shown[0] = done // step
            print(f"bench: {done}/{total} runs", file=sys.stderr, flush=True)

    if mission is None:
        summary, runs = run_family_bench(
            families or [],
            seeds,
            args.policy,
            args.jobs,
            progress,
            args.plant,
            transform=(lambda m: _with_method(m, args.method)) if args.method else None,
        )
    else:
        summary, runs = run_bench(mission, seeds, args.policy, args.jobs, progress, args.batch)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "runs.jsonl", "w") as fh:
            for r in runs:
                fh.write(json.dumps(r) + "\n")
        (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        if mission is not None:  # one world to draw the risk map on
            from swarmgcs.sim.avoidance_plots import write_bench_plots  # issue 3

            write_bench_plots([r for r in runs if "refused" not in r], mission, args.out)
    if args.json:
        print(json.dumps(summary))
    else:
        s = summary
        refused = f", {s['runs_refused']} refused before flight" if s["runs_refused"] else ""
        print(
            f"{s['runs']} runs (seeds {seeds.start}:{seeds.stop}, policy {s['policy']}): "
            f"{s['runs_reached_goal']} reached the goal, {s['runs_with_collision']} with a collision{refused}"
        )
        for name, fs in s.get("families", {}).items():
            fit = fs.get("by_fits", {}).get("True", {}).get("runs", 0)
            print(
                f"  family {name:12s} {fs['runs']} runs: {fs['runs_reached_goal']} reached the goal, "
                f"{fs['runs_with_collision']} with a collision; the formation fits the bore in {fit}"
            )
        for r in runs:
            for reason in r.get("refused", ()):
                print(f"  seed {r['seed']} refused: {reason}")
        for key in (
            "formation_error_p50_m",
            "formation_error_p90_m",
            "min_obstacle_clearance_m",
            "setpoint_rate_hz",
            "mission_time_s",
            "wall_time_s",
        ):
            st = s.get(key, {})
            if st.get("median") is not None:
                print(
                    f"  {key:28s} median {st['median']:.3f}  p90 {st['p90']:.3f}"
                    f"  min {st['min']:.3f}  max {st['max']:.3f}"
                )
    # Every seed refused: nothing was flown, which is the pre-flight check's exit status.
    return InfeasibleMission.exit_status if summary["runs_refused"] == summary["runs"] > 0 else 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from swarmgcs.sim.compare import LABELS, compare, markdown_table, write_comparison

    seeds = _seed_range(args.seeds)
    if args.jobs is not None and args.jobs < 1:
        raise UsageError(f"--jobs: must be >= 1, got {args.jobs}")
    if args.batch < 1:
        raise UsageError(f"--batch: must be >= 1, got {args.batch}")
    mission = _load_mission(args.mission)
    step = max(1, len(seeds) // 10)
    tty = sys.stderr.isatty()
    shown: dict[str, int] = {}  # tenths printed per method (a batch finishes several runs at once)

    def progress(method: str, done: int, total: int) -> None:
        text = f"compare: {LABELS[method]} {done}/{total} runs"
        if tty:
            print(f"\r{text}", end="" if done < total else "\n", file=sys.stderr, flush=True)
        elif done // step > shown.get(method, 0) or done == total:
            shown[method] = done // step
            print(text, file=sys.stderr, flush=True)

    comparison, runs = compare(mission, seeds, args.jobs, progress, args.plant, args.batch)
    write_comparison(comparison, runs, mission, args.out)
    print(markdown_table(comparison), end="")
    print(f"(seeds {seeds.start}:{seeds.stop}, {comparison['wall_time_s']:.0f} s; written to {args.out}/)")
    # Every seed refused by the pre-flight check: nothing was flown, the bench's exit status.
    flown = sum(c["table"]["runs_flown"] for c in comparison["methods"].values())
    return InfeasibleMission.exit_status if flown == 0 else 0


def _check_speedup_and_seed(args: argparse.Namespace) -> None:
    if not args.speedup > 0:  # also NaN
        raise UsageError(f"--speedup: must be > 0, got {args.speedup}")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")


def _cmd_fly(args: argparse.Namespace) -> int:
    from swarmgcs.runtime.app import FlyOptions, run_fly

    _check_speedup_and_seed(args)
    mission = _with_method(_with_plant(_load_mission(args.mission), args.plant), args.method)
    if args.monitor:
        from swarmgcs.runtime.monitor import MonitorOptions, run_monitor

        if args.connect or args.signing_key or args.require_signed or args.provision_signing:
            raise UsageError("--monitor: the agents hold the MAVLink links; give no --connect or signing options")
        return run_monitor(mission, MonitorOptions(*_zenoh_endpoints(args), args.out, args.quiet))
    _refuse_infeasible(mission, mission.seed if args.seed is None else args.seed)
    listen, connect = _zenoh_endpoints(args)
    options = FlyOptions(
        urls=tuple(args.connect) if args.connect else None,
        speedup=args.speedup,
        personality=args.personality,
        seed=args.seed,
        out=args.out,
        quiet=args.quiet or args.json,
        port_offset=args.port_offset,
        mission_path=args.mission,
        zenoh_listen=listen,
        zenoh_connect=connect,
        bus=not args.no_bus,
        lockstep=args.lockstep,
        signing=_signing(args, mission),
        forwards=tuple(args.forward or ()),
        forward_commands=args.forward_commands,
    )
    if args.forward_commands and not args.forward:
        raise UsageError("--forward-commands: give a --forward URL")
    result = run_fly(mission, options)
    m = result.metrics or {}
    summary = (
        f", formation error p50 {m['formation_error_p50_m']:.3f} m, {m['setpoint_rate_hz']:.2f} setpoints/s per vehicle"
        if m.get("formation_error_p50_m") is not None
        else ""
    )
    return _report(args, result, "", f"mission {mission.name}", summary)


def _report(args: argparse.Namespace, result: Any, who: str, title: str, summary: str) -> int:
    """A flight's end on the terminal (``fly``, ``agent``): the metrics as JSON with ``--json``,
    the error on stderr, else one line ``TITLE: outcome SUMMARY; logs in FOLDER/``; returns the
    exit status."""
    if args.json and result.metrics is not None:
        print(json.dumps(result.metrics))
    if result.error:
        print(f"swarmgcs: {who}{result.outcome.name.lower()}: {result.error}", file=sys.stderr)
    elif not args.json:
        print(f"{title}: {result.outcome.name.lower()}{summary}; logs in {result.folder}/")
    return result.outcome.value


def _zenoh_endpoints(args: argparse.Namespace) -> tuple[tuple[str, ...] | None, tuple[str, ...] | None]:
    """``--zenoh-listen`` and ``--zenoh-connect`` as given (None: the mission's ``bus:`` section)."""
    return (
        tuple(args.zenoh_listen) if args.zenoh_listen else None,
        tuple(args.zenoh_connect) if args.zenoh_connect else None,
    )


def _cmd_agent(args: argparse.Namespace) -> int:
    from swarmgcs.runtime.agent import AgentOptions, run_agent

    _check_speedup_and_seed(args)
    if args.speedup == float("inf"):
        raise UsageError("--speedup: an agent paces by its vehicle's clock; give a number")
    mission = _with_plant(_load_mission(args.mission), args.plant)
    _refuse_infeasible(mission, mission.seed if args.seed is None else args.seed)
    listen, connect = _zenoh_endpoints(args)
    options = AgentOptions(
        args.vehicle_id,
        url=args.connect,
        speedup=args.speedup,
        personality=args.personality,
        seed=args.seed,
        out=args.out,
        quiet=args.quiet or args.json,
        port_offset=args.port_offset,
        zenoh_listen=listen,
        zenoh_connect=connect,
        lockstep=args.lockstep,
        signing=_signing(args, mission),
    )
    result = run_agent(mission, options)
    m = result.metrics or {}
    summary = (
        f", own formation error p50 {m['own_formation_error_p50_m']:.3f} m"
        if m.get("own_formation_error_p50_m") is not None
        else ""
    )
    return _report(args, result, f"agent {args.vehicle_id}: ", f"agent {args.vehicle_id} ({mission.name})", summary)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "sim":
            return _cmd_sim(args)
        if args.command == "fly":
            return _cmd_fly(args)
        if args.command == "bench":
            return _cmd_bench(args)
        if args.command == "agent":
            return _cmd_agent(args)
        if args.command == "family":
            return _cmd_family(args)
        if args.command == "compare":
            return _cmd_compare(args)
    except SwarmgcsError as exc:
        print(f"swarmgcs: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("swarmgcs: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())
