"""Autopilot personalities: everything that differs between PX4 and ArduPilot."""

from __future__ import annotations

from .ardupilot import ArduPilotPersonality
from .base import Personality
from .px4 import PX4Personality

PERSONALITIES: dict[str, type[Personality]] = {
    "px4": PX4Personality,
    "ardupilot": ArduPilotPersonality,
}

__all__ = ["PERSONALITIES", "Personality", "PX4Personality", "ArduPilotPersonality"]
