"""The issue-6 command-line options fail early and clearly (exit 2, one line, nothing started)."""

from __future__ import annotations

from swarmgcs.cli.main import main

from ..conftest import TUNNEL_YAML


def test_a_wildcard_or_malformed_zenoh_endpoint_is_a_usage_error_before_anything_starts(tmp_path, capsys):
    for flag, bad, why in (
        ("--zenoh-listen", "tcp/0.0.0.0:7447", "wildcard"),
        ("--zenoh-connect", "127.0.0.1:7447", "PROTO/HOST:PORT"),
    ):
        out = tmp_path / flag.strip("-")
        assert main(["fly", str(TUNNEL_YAML), flag, bad, "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and why in err[0] and bad in err[0]
        assert not out.exists()
        assert main(["agent", str(TUNNEL_YAML), "--id", "1", flag, bad, "--out", str(out)]) == 2
        assert why in capsys.readouterr().err and not out.exists()


def test_agent_id_must_be_in_the_mission_and_the_monitor_takes_no_mavlink_urls(tmp_path, capsys):
    assert main(["agent", str(TUNNEL_YAML), "--id", "9", "--out", str(tmp_path / "a")]) == 2
    assert "vehicle 9 is not in the mission (ids 1, 2, 3, 4, 5)" in capsys.readouterr().err
    assert main(["fly", str(TUNNEL_YAML), "--monitor", "--connect", "udpin:127.0.0.1:14540"]) == 2
    assert "--monitor" in capsys.readouterr().err
