"""Autopilot strategies: each autopilot's modes, take-off semantics and loss-of-setpoint settings."""

import math
from dataclasses import replace

import pytest

from swarmgcs.autopilots import ArduPilotStrategy, PX4Strategy, strategy_for
from swarmgcs.autopilots.base import UnsupportedAutopilot
from swarmgcs.mavlink.codec import mavlink
from swarmgcs.mission.schema import AutopilotConfig

CFG = AutopilotConfig()


def test_chosen_from_the_heartbeat():
    assert isinstance(strategy_for(mavlink.MAV_AUTOPILOT_PX4, CFG), PX4Strategy)
    assert isinstance(strategy_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, CFG), ArduPilotStrategy)
    with pytest.raises(UnsupportedAutopilot, match="udpin:x: autopilot MAV_AUTOPILOT_GENERIC is not supported"):
        strategy_for(mavlink.MAV_AUTOPILOT_GENERIC, CFG, "udpin:x")


def test_px4_modes_and_commands():
    s = PX4Strategy(CFG)
    assert s.mode_name(6 << 16) == "OFFBOARD"
    assert s.mode_name((4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert s.in_mode((4 << 16) | (6 << 24), "land") and not s.in_mode((4 << 16) | (3 << 24), "land")
    cmd = s.set_mode("offboard")
    assert cmd.command == 176 and cmd.params == (1.0, 6.0, 0.0)  # param1 = 1, param2 = main, param3 = sub
    assert s.set_mode("hold").params == (1.0, 4.0, 3.0)
    t = s.takeoff(20.0, home_amsl_m=488.0)
    assert t.command == 22 and t.params[6] == 508.0  # PX4 takes AMSL
    assert math.isnan(t.params[0]) and math.isnan(t.params[3])


def test_ardupilot_modes_and_commands():
    s = ArduPilotStrategy(CFG)
    assert s.mode_name(4) == "GUIDED" and s.mode_name(17) == "BRAKE"
    assert s.set_mode("brake").params == (1.0, 17.0)
    assert s.set_mode("land").params == (1.0, 9.0)
    assert s.takeoff(20.0, home_amsl_m=488.0).params[6] == 20.0  # ArduPilot takes metres above home
    assert s.launch == ("offboard", "arm", "takeoff") and s.safe_stop == "brake"


def test_loss_of_setpoints_is_set_explicitly():
    px4 = {p.name: p for p in PX4Strategy(CFG).loss_params()}
    assert px4["COM_OF_LOSS_T"].value == 1.0 and px4["COM_OF_LOSS_T"].param_type == mavlink.MAV_PARAM_TYPE_REAL32
    assert px4["COM_OBL_RC_ACT"].value == 5  # hold, never the default 0 that sinks and lands
    assert {p.name: p.value for p in PX4Strategy(replace(CFG, on_setpoint_loss="land")).loss_params()}[
        "COM_OBL_RC_ACT"
    ] == 4
    ap = {p.name: p.value for p in ArduPilotStrategy(CFG).loss_params()}
    assert ap == {"GUID_TIMEOUT": 1.0, "GUID_OPTIONS": 48.0}


def test_keepalive_stays_inside_each_autopilots_deadline():
    for timeout in (0.5, 1.0, 3.0):
        cfg = replace(CFG, setpoint_timeout_s=timeout)
        px4, ap = PX4Strategy(cfg), ArduPilotStrategy(cfg)
        assert px4.keepalive_s < 0.5 and px4.keepalive_s <= timeout / 2.5  # PX4: > 2 Hz
        assert ap.keepalive_s == pytest.approx(timeout / 2.5)
