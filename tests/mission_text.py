"""Variants of ``missions/tunnel.yaml`` as text, for the tests that fly it in other processes
(they take a file): each transform checks that what it replaces is there, so a changed mission
fails here and not as a puzzling flight."""

from __future__ import annotations

from pathlib import Path

from .conftest import TUNNEL_YAML

#: The shared 2-core box stalls whole processes: in one full-suite run the leader's agent went
#: 0.5 s of wall time without sending (1 s of mission time at speedup 2) and PX4's offboard-loss
#: failsafe took its vehicle (docs/decisions.md). The multi-process tests therefore give the
#: vehicles a 2 s setpoint timeout (COM_OF_LOSS_T, set and read back before flight); nothing
#: else about the mission changes.
SETPOINT_TIMEOUT_S = 2.0
_AUTOPILOT = "autopilot:\n  personality: px4"


def _replace(text: str, old: str, new: str) -> str:
    assert old in text, f"missions/tunnel.yaml no longer has {old!r}"
    return text.replace(old, new, 1)


def tolerant(text: str) -> str:
    return _replace(text, _AUTOPILOT, _AUTOPILOT + f"\n  setpoint_timeout_s: {SETPOINT_TIMEOUT_S}")


def clear(text: str) -> str:
    """No obstacles (the tests about links, monitoring and shutdown)."""
    assert "  bands:" in text and "  radial_fraction_max" in text
    return text[: text.index("  bands:")] + "  bands: []\n" + text[text.index("  radial_fraction_max") :]


def short(text: str) -> str:
    """The tunnel's first 40 m (of 80), its bend scaled with it, and of the obstacles the first
    two groups (15–25 m and 30–36 m from the entrance, 5 obstacles), for the process flights
    whose point is not the whole traverse: the formation phase is most of a flight's CPU."""
    text = _replace(text, "end_m: [90.0, 0.0, 20.0]", "end_m: [50.0, 0.0, 20.0]")
    text = _replace(text, "bend_m: 20.0 ", "bend_m: 10.0 ")
    if "  bands: []" in text:  # cleared already
        return text
    for band in ("{count: 5, from_m: 40.0, to_m: 60.0}", "{count: 2, from_m: 62.0, to_m: 66.0}"):
        text = _replace(text, f"    - {band}", "    #")
    return _replace(text, "    - {count: 3, from_m: 72.0, to_m: 83.0}", "    #")


def hovering(text: str) -> str:
    """Hold at the goal instead of flying out and landing (``autopilot.finish: hold``): the finish
    (out of the tunnel, 20 m down at PX4's 0.7 m/s, disarm) is 45 of the mission's 144 s."""
    return _replace(text, _AUTOPILOT, _AUTOPILOT + "\n  finish: hold")


def write_variant(folder: Path, name: str, *transforms) -> Path:
    """``missions/tunnel.yaml`` through ``transforms`` (in order), written to ``folder/name``."""
    text = TUNNEL_YAML.read_text()
    for f in transforms:
        text = f(text)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(text)
    return path
