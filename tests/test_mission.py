"""Typed missions: the article's values load; every bad mission fails in one line, exit status 2."""

import dataclasses
import re
import subprocess
import sys
from pathlib import Path

import pytest

from swarmgcs.cli.main import main
from swarmgcs.errors import MissionError
from swarmgcs.mission import load_mission

from .conftest import ENV, TUNNEL_YAML


def test_tunnel_mission_has_the_articles_values(mission):
    assert mission.tunnel.start_m == (10.0, 0.0, 20.0) and mission.tunnel.end_m == (90.0, 0.0, 20.0)
    assert (mission.limits.v_max_mps, mission.limits.a_max_mps2) == (12.0, 10.0)
    t = mission.trigger
    assert (t.delta_base_m, t.delta_max_m, t.delta_min_m, t.alpha_inc, t.alpha_dec, t.cooldown_s, t.window) == (
        0.5,
        3.0,
        0.15,
        0.04,
        0.25,
        0.6,
        10,
    )
    assert (mission.gains.k_i, mission.gains.k_f) == (0.15, 0.6)
    # issue 11: k_p, k_d depart from Table 1's 2.0, 1.5 for the identified plants (docs/decisions.md)
    assert (mission.gains.k_p, mission.gains.k_d) == (3.0, 3.0)
    assert mission.impulse.k_base == 6.5
    assert mission.formation.leader_id == 3 and mission.formation.spacing_m == 8.0
    assert sum(b.count for b in mission.obstacles.bands) == 15
    assert mission.control.rate_hz == 50.0
    assert mission.leader_vehicle.id == 3


def test_mission_is_immutable(mission):
    with pytest.raises(dataclasses.FrozenInstanceError):
        mission.trigger.delta_base_m = 1.0


def test_every_value_in_the_mission_file_says_where_it_comes_from():
    for n, line in enumerate(TUNNEL_YAML.read_text().splitlines(), 1):
        body = line.split("#")[0]
        scalar = re.match(r"^\s*[a-z_0-9]+:\s*\S", body) and not body.rstrip().endswith(":")
        if scalar and not body.lstrip().startswith("- "):
            assert "Source:" in line or "Reason:" in line or _continued(n), f"line {n} has no source or reason: {line}"


def _continued(n: int) -> bool:
    lines = TUNNEL_YAML.read_text().splitlines()
    return lines[n - 1].strip().startswith("name:")  # the mission name is a label, not a value


def _mutated(tmp_path: Path, old: str, new: str) -> Path:
    text = TUNNEL_YAML.read_text()
    assert old in text
    path = tmp_path / "bad.yaml"
    path.write_text(text.replace(old, new, 1))
    return path


def _line_of(path: Path, needle: str) -> int:
    return next(i for i, ln in enumerate(path.read_text().splitlines(), 1) if needle in ln)


CASES = [
    # (old, new, key path, message fragment, needle for the line)
    ("  k_p: 3.0 ", "  k_pp: 3.0 ", "gains.k_pp", "unknown key (did you mean 'k_p'?)", "k_pp:"),
    ("rate_hz: 50.0", "rate_hz: fast", "control.rate_hz", "must be a number, got the string 'fast'", "rate_hz:"),
    ("delta_min_m: 0.15", "delta_min_m: -0.1", "trigger.delta_min_m", "must be > 0.0, got -0.1", "delta_min_m:"),
    ("window: 10 ", "window: 2.5 ", "trigger.window", "must be an integer", "window:"),
    ("start_m: [10.0, 0.0, 20.0]", "start_m: [10.0, 0.0]", "tunnel.start_m", "must have 3 items, got 2", "start_m:"),
    ("policy: event", "policy: sometimes", "transmission.policy", "must be one of 'event', 'periodic'", "policy:"),
    ("leader_id: 3 ", "leader_id: 9 ", "formation.leader_id", "9 is not a vehicle id", None),
    ("{id: 2,", "{id: 1,", "vehicles", "ids must be unique", "vehicles:"),
    (
        "radius_variation: 0.3",
        "radius_variation: 1.5",
        "tunnel.radius_variation",
        "must be < 1.0, got 1.5",
        "radius_variation:",
    ),
    ("rate_hz: 25.0", "rate_hz: 30.0", "perception.rate_hz", "must divide control.rate_hz", None),
]


@pytest.mark.parametrize("old,new,key,message,needle", CASES)
def test_bad_value_names_file_key_and_line(tmp_path, old, new, key, message, needle):
    path = _mutated(tmp_path, old, new)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith(str(path))
    assert f" {key}:" in text and message in text
    if needle is not None:
        assert info.value.line == _line_of(path, needle)


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = _mutated(tmp_path, "  bend_m: 20.0", "  bend_m: [20.0")
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert "YAML syntax error" in str(info.value) and info.value.line is not None


def test_missing_file_and_missing_key(tmp_path):
    with pytest.raises(MissionError, match=r"nope\.yaml: no such file"):
        load_mission(tmp_path / "nope.yaml")
    path = tmp_path / "m.yaml"
    path.write_text("name: x\nvehicles: [{id: 1}]\n")
    with pytest.raises(MissionError, match=r"m\.yaml:1: origin: missing required key"):
        load_mission(path)


def test_unplaceable_obstacles_fail_at_load(tmp_path):
    path = _mutated(tmp_path, "{count: 3, from_m: 15.0, to_m: 25.0}", "{count: 40, from_m: 15.0, to_m: 16.0}")
    with pytest.raises(MissionError, match="obstacles.bands: cannot place 40 obstacles"):
        load_mission(path)


@pytest.mark.parametrize("old,new", [("  k_p: 3.0 ", "  k_pp: 3.0 "), ("  bend_m: 20.0", "  bend_m: [20.0")])
def test_cli_exits_2_with_one_line_and_no_traceback(tmp_path, old, new):
    path = _mutated(tmp_path, old, new)
    proc = subprocess.run(
        [sys.executable, "-m", "swarmgcs", "sim", str(path), "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        env=ENV,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(path) in lines[0]


def test_cli_missing_file_exit_2(capsys, tmp_path):
    assert main(["sim", str(tmp_path / "none.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("none.yaml: no such file") and len(err.splitlines()) == 1


def test_cli_bad_seed_range(capsys):
    assert main(["bench", str(TUNNEL_YAML), "--seeds", "5:3"]) == 2
    assert "--seeds" in capsys.readouterr().err


def test_emulator_faults_section_loads_typed_and_checked(tmp_path):
    base = TUNNEL_YAML.read_text()
    good = tmp_path / "faults.yaml"
    good.write_text(
        base
        + """
emulator:
  faults:
    seed: 3
    links:
      - {vehicle: 2, link: 0, direction: up, loss: 0.2, latency_s: 0.05, outages_s: [[10.0, 15.0]]}
    failures:
      - {vehicle: 4, at_s: 30.0, kind: power}
"""
    )
    m = load_mission(good)
    assert m.emulator.faults.links[0].outages_s == ((10.0, 15.0),)
    assert m.emulator.faults.failures[0].kind == "power"
    from sitl_bridge.mission_config import config_from_mission

    cfg = config_from_mission(m)
    assert cfg.faults.link_fault(2, 0, "up").loss == 0.2 and cfg.faults.link_fault(1, 0, "up").loss == 0.0
    assert cfg.faults.failures[0].vehicle == 4
    bad = tmp_path / "bad_faults.yaml"
    bad.write_text(base + "\nemulator:\n  faults:\n    links:\n      - {loss: 1.5}\n")
    with pytest.raises(MissionError, match=r"emulator\.faults\.links\[0\]\.loss: must be <= 1\.0, got 1\.5"):
        load_mission(bad)
