"""What the autopilot does with each incoming message (shared by both personalities).

Commands are answered with COMMAND_ACK addressed to the sender's sysid/compid (MAVSDK drops
ACKs not from the target to it). Messages addressed to another system are ignored, as
both autopilots' routing does.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from . import telemetry
from .mav import AUTOPILOT_COMPID, Message, mavlink
from .personalities.base import ACCEPTED, DENIED, FORCE_MAGIC, UNSUPPORTED

if TYPE_CHECKING:
    from .autopilot import Autopilot

M = mavlink

#: MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520) and MAV_CMD_REQUEST_MESSAGE (512).
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_CAPABILITIES = 520
CMD_SET_MESSAGE_INTERVAL = 511


def _for_me(ap: Autopilot, msg: Message) -> bool:
    ts = getattr(msg, "target_system", 0)
    tc = getattr(msg, "target_component", 0)
    return ts in (0, ap.sysid) and tc in (0, AUTOPILOT_COMPID)


def dispatch(ap: Autopilot, msg: Message, link: int) -> None:
    mid = msg.get_msgId()
    handler = _HANDLERS.get(mid)
    if handler is None:
        ap.counters.unhandled += 1
        return
    if mid not in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_TIMESYNC) and not _for_me(ap, msg):
        return
    handler(ap, msg, link)


def on_heartbeat(ap: Autopilot, msg: Message, link: int) -> None:
    if msg.type == M.MAV_TYPE_GCS:
        ap.links[link].gcs_seen = True
    if ap.personality.gcs_heartbeat_counts(msg):
        ap.last_gcs_heartbeat_s = ap.now_s


def on_timesync(ap: Autopilot, msg: Message, link: int) -> None:
    if msg.tc1 == 0:
        ap.emit(link, M.MAVLink_timesync_message(int(ap.time_usec * 1000), msg.ts1))


def on_command_long(ap: Autopilot, msg: Message, link: int) -> None:
    params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    command(ap, msg, link, msg.command, params, amsl_alt=None)


def on_command_int(ap: Autopilot, msg: Message, link: int) -> None:
    params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    amsl = msg.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
    command(ap, msg, link, msg.command, params, amsl_alt=amsl)


def command(
    ap: Autopilot,
    msg: Message,
    link: int,
    cmd: int,
    p: tuple[float, ...],
    amsl_alt: bool | None,
) -> None:
    now = ap.now_s
    result, text = UNSUPPORTED, None
    after = None
    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
        result, text = ap.request_arm(p[0] > 0.5, abs(p[1] - FORCE_MAGIC) < 0.5, now)
    elif cmd == M.MAV_CMD_NAV_TAKEOFF:
        result, text = ap.personality.takeoff(p[6], bool(amsl_alt), now)
    elif cmd == M.MAV_CMD_NAV_LAND:
        result, text = ap.personality.request_mode(ap.personality.land_mode(), now)
    elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        result, text = ap.personality.request_mode(ap.personality.rtl_mode(), now)
    elif cmd == M.MAV_CMD_DO_SET_MODE:
        mode = ap.personality.mode_from_command(p[0], p[1], p[2])
        if mode is None:
            result = DENIED
        else:
            result, text = ap.personality.request_mode(mode, now)
    elif cmd == CMD_REQUEST_MESSAGE:
        mid = int(p[0])
        builder = telemetry.BUILDERS.get(mid) if mid not in ap.personality.unsupported_messages else None
        built = builder(ap) if builder is not None else None
        if built is None:
            result = DENIED
        else:
            result = ACCEPTED
            after = built
    elif cmd == CMD_REQUEST_CAPABILITIES:
        result, after = ACCEPTED, telemetry.autopilot_version(ap)
    elif cmd == CMD_SET_MESSAGE_INTERVAL:
        mid, interval_us = int(p[0]), p[1]
        if mid not in telemetry.BUILDERS or mid in ap.personality.unsupported_messages:
            result = DENIED
        else:
            if interval_us < -0.5:
                rate = 0.0
            elif abs(interval_us) < 0.5:
                rate = ap.personality.default_rate_hz(mid, ap.cfg.telemetry_rate_hz)
            else:
                rate = 1e6 / interval_us
            ap.set_stream(link, mid, rate)
            result = ACCEPTED
    ap.ack(link, msg, cmd, result)
    if text:
        ap.statustext(text, M.MAV_SEVERITY_CRITICAL if result != ACCEPTED else M.MAV_SEVERITY_INFO)
    if after is not None:
        ap.emit(link, after)


def on_set_mode(ap: Autopilot, msg: Message, link: int) -> None:
    if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return
    mode = ap.personality.mode_from_custom(msg.custom_mode)
    if mode is not None:
        result, text = ap.personality.request_mode(mode, ap.now_s)
        if text:
            ap.statustext(text, M.MAV_SEVERITY_CRITICAL)
        # ArduPilot and PX4 answer SET_MODE with a COMMAND_ACK for command id 11 (SET_MODE).
        ap.ack(link, msg, M.MAVLINK_MSG_ID_SET_MODE, result)


def on_set_position_target_local_ned(ap: Autopilot, msg: Message, link: int) -> None:
    sp = ap.personality.setpoint(msg, ap.now_s)
    if sp is None:
        ap.counters.rejected_setpoints += 1


def on_request_data_stream(ap: Autopilot, msg: Message, link: int) -> None:
    if not ap.personality.honours_request_data_stream:
        return
    groups = list(telemetry.DATA_STREAMS) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
    rate = float(msg.req_message_rate) if msg.start_stop else 0.0
    for g in groups:
        for mid in telemetry.DATA_STREAMS.get(g, ()):
            ap.set_stream(link, mid, rate)


def on_setup_signing(ap: Autopilot, msg: Message, link: int) -> None:
    ap.signing.setup(bytes(msg.secret_key), msg.initial_timestamp)


# -- parameters ---------------------------------------------------------------------------
def _param_value(ap: Autopilot, name: str) -> Message:
    ptype = ap.param_types[name]
    raw = ap.personality.encode_param(ap.params[name], ptype)
    return M.MAVLink_param_value_message(name.encode(), raw, ptype, len(ap.param_names), ap.param_names.index(name))


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\0", 1)[0]


def on_param_request_list(ap: Autopilot, msg: Message, link: int) -> None:
    for name in ap.param_names:
        ap.emit(link, _param_value(ap, name))


def on_param_request_read(ap: Autopilot, msg: Message, link: int) -> None:
    if msg.param_index >= 0:
        if msg.param_index < len(ap.param_names):
            ap.emit(link, _param_value(ap, ap.param_names[msg.param_index]))
        return
    name = _param_name(msg.param_id)
    if name in ap.params:
        ap.emit(link, _param_value(ap, name))


def on_param_set(ap: Autopilot, msg: Message, link: int) -> None:
    name = _param_name(msg.param_id)
    if name not in ap.params or not math.isfinite(msg.param_value):
        return
    ptype = ap.param_types[name]
    value = ap.personality.decode_param(msg.param_value, ptype)
    if not math.isfinite(value):
        return
    ap.params[name] = value if ptype == M.MAV_PARAM_TYPE_REAL32 else float(int(value))
    # Both autopilots broadcast the new value on all links.
    ap.emit_all(_param_value(ap, name))


_HANDLERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: on_heartbeat,
    M.MAVLINK_MSG_ID_TIMESYNC: on_timesync,
    M.MAVLINK_MSG_ID_COMMAND_LONG: on_command_long,
    M.MAVLINK_MSG_ID_COMMAND_INT: on_command_int,
    M.MAVLINK_MSG_ID_SET_MODE: on_set_mode,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: on_set_position_target_local_ned,
    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: on_request_data_stream,
    M.MAVLINK_MSG_ID_SETUP_SIGNING: on_setup_signing,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: on_param_request_list,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: on_param_request_read,
    M.MAVLINK_MSG_ID_PARAM_SET: on_param_set,
}
