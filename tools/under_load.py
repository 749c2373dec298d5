#!/usr/bin/env python3
"""Run a command several times beside CPU burners, and say how each run ended (issue 14).

Load must not change results (the brief's rule 8). This starts ``--burners`` processes that spin
(``python3 -c 'while True: pass'``, the issue's burner), runs the command ``--runs`` times one
after the other, kills the burners (also on Ctrl+C), and prints one JSON line a run: exit status,
wall seconds, the load average before and after, and, with ``--json-metrics``, the command's own
JSON on stdout (``swarmgcs fly ... --json``), so flights under load can be set beside one on an
idle machine. Examples::

    python3 tools/under_load.py --runs 3 -- python3 -m pytest -q
    python3 tools/under_load.py --runs 5 --json-metrics -- \\
        swarmgcs fly missions/tunnel.yaml --speedup 10 --seed 42 --json --quiet
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def _burners(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--burners", type=int, default=2, help="spinning processes beside the command (default 2)")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--json-metrics", action="store_true", help="keep the command's stdout JSON in the report")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="after --: the command to run")
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("give the command after --")
    burners = _burners(args.burners)
    failures = 0
    try:
        for run in range(args.runs):
            load_before = os.getloadavg()[0]
            t0 = time.monotonic()
            proc = subprocess.run(cmd, stdout=subprocess.PIPE if args.json_metrics else None, text=True)
            report: dict = {
                "run": run,
                "burners": args.burners,
                "returncode": proc.returncode,
                "wall_s": round(time.monotonic() - t0, 1),
                "load_before": round(load_before, 2),
                "load_after": round(os.getloadavg()[0], 2),
            }
            if args.json_metrics:
                try:
                    report["metrics"] = json.loads(proc.stdout)
                except json.JSONDecodeError:
                    report["stdout_tail"] = proc.stdout[-2000:]
            failures += proc.returncode != 0
            print(json.dumps(report), flush=True)
    finally:
        _stop(burners)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
