"""10,000 random and mutated datagrams: nothing escapes, the vehicle keeps flying and answering."""

from __future__ import annotations

import random
import socket
import time

import pytest

from sitl_bridge.bridge import Bridge
from sitl_bridge.config import BridgeConfig
from sitl_bridge.mav import mavlink as M
from sitl_bridge.mav import new_codec

from .helpers import ACCEL_ONLY, Driver, ap_cfg, free_port_plan, px4_cfg

N_DATAGRAMS = 10_000


def _corpus(rng: random.Random) -> list[bytes]:
    """Valid packets to mutate. Those that would legitimately change the flight (arm, land,
    modes, parameters, signing, setpoints) are addressed to another system, which the vehicle
    must ignore; the ones addressed to it only query."""
    c = new_codec(255, 190)
    other = [
        M.MAVLink_command_long_message(2, 1, cmd, 0, *(rng.uniform(-1e4, 1e4) for _ in range(7)))
        for cmd in (400, 22, 21, 176, 511, 20, 0, 65535)
    ] + [
        M.MAVLink_command_int_message(2, 1, rng.randrange(20), 176, 0, 0, 1, 4, 3, 0, 0, 0, 0),
        M.MAVLink_set_position_target_local_ned_message(
            0,
            2,
            1,
            rng.randrange(20),
            rng.randrange(4096),
            *(rng.uniform(-2000, 2000) for _ in range(11)),
        ),
        M.MAVLink_param_set_message(2, 1, b"COM_OF_LOSS_T", float("nan"), 9),
        M.MAVLink_set_mode_message(2, 1, 0xFFFFFFFF),
        M.MAVLink_setup_signing_message(2, 1, bytes(range(32)), 0),
    ]
    mine = [
        M.MAVLink_command_long_message(1, 1, 512, 0, rng.randrange(300), 0, 0, 0, 0, 0, 0),
        M.MAVLink_command_long_message(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_param_request_read_message(1, 1, b"\xff\xfe", 30000),
        M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1),
        M.MAVLink_param_request_list_message(1, 1),
        M.MAVLink_timesync_message(0, -1),
        M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
        M.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7),
    ]
    return [m.pack(c) for m in other + mine]


def _mutant(rng: random.Random, corpus: list[bytes]) -> bytes:
    kind = rng.random()
    if kind < 0.3:
        return bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 300)))
    base = bytearray(rng.choice(corpus))
    if kind < 0.6:
        for _ in range(rng.randrange(1, 6)):
            base[rng.randrange(len(base))] = rng.getrandbits(8)
    elif kind < 0.75:
        base = base[: rng.randrange(len(base) + 1)]
    elif kind < 0.9:
        base = base + bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 50)))
    else:
        base = bytearray(b"".join(rng.choice(corpus) for _ in range(rng.randrange(2, 8))))
    return bytes(base)


@pytest.mark.parametrize("cfg", [px4_cfg, ap_cfg], ids=["px4", "ardupilot"])
def test_fuzz_sans_io_vehicle_keeps_flying(cfg):
    rng = random.Random(1234)
    d = Driver(cfg())
    ap = d.vehicle()
    personality = ap.personality.name
    d.heartbeat()
    if personality == "px4":
        d.command(176, 1, 6, 0)
        d.run(0.3, every=lambda: d.accel((0, 0, 0)))
        d.command(400, 1)
    else:
        d.command(176, 1, 4)
        d.command(400, 1)
        d.command(22, 0, 0, 0, 0, 0, 0, 5.0)
        d.run(8.0)
    corpus = _corpus(rng)
    raised = 0
    for n in range(N_DATAGRAMS):
        try:
            d.send_raw(_mutant(rng, corpus))
            if personality == "px4":
                ap.drop_partial(0)
        except Exception:  # noqa: BLE001
            raised += 1
        if n % 20 == 0:
            d.accel((0, 0, -1.0 if personality == "px4" and ap.position_m[2] < 3 else 0.0))
            d.run(0.02)
    assert raised == 0
    assert ap.counters.internal_errors == 0
    assert ap.counters.bad_data > 1000  # the garbage was seen and counted
    # Still flying (not crashed, armed, airborne) and still answering.
    assert ap.armed and not ap.crashed and ap.position_m[2] > 1.0
    # A TCP stream may hold a partial garbage packet: retry as clients do (MAVSDK: 3 retries).
    acks = []
    for _ in range(4):
        msgs = d.send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
        acks = [m for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == 512]
        if acks:
            break
    assert acks and acks[0].result == 0 and acks[0].target_system == 255
    z0 = ap.position_m[2]
    d.run(1.0, every=lambda: d.accel((0, 0, -1.0)))
    assert ap.position_m[2] > z0  # still obeys setpoints (climbs on -z)


def _wait(pred, what: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.0005)


@pytest.mark.network
def test_fuzz_over_the_px4_udp_port():
    """10,000 fuzz datagrams over the real UDP port, every one of them delivered.

    Stall-tolerant by flow control, not by a budget: the sender sends a batch of 50 datagrams
    and a setpoint, then waits until the vehicle has taken all of them in (its own receive
    counter) before the next batch. At most 51 datagrams are in flight, far below the socket's
    receive buffer, so the kernel drops none however long the bridge's thread is not scheduled
    (blasting them, a run with two CPU burners got 8,984 of 10,000 through in 30,000 sent), and
    the test asserts that all 10,000 arrived. Setpoints follow the vehicle's progress, so a stall
    of this thread is a stall of the stream: COM_OF_LOSS_T is 5 s of sim time (1 s of wall time
    at speedup 5, the PX4 default 1 s is 0.2 s), the vehicle's offboard-loss failsafe being no
    part of what this test checks.
    """
    cfg = BridgeConfig(
        count=1,
        personality="px4",
        speedup=5.0,
        ports=free_port_plan(),
        telemetry_rate_hz=10.0,
        params=(("COM_OF_LOSS_T", 5.0),),
    )
    rng = random.Random(99)
    corpus = _corpus(rng)
    (local, _remote), _ = cfg.ports.px4(0)
    with Bridge(cfg) as bridge:
        ap = bridge.vehicles[0]
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        try:
            gcs = new_codec(255, 190)
            send = lambda m: s.sendto(m.pack(gcs), ("127.0.0.1", local))  # noqa: E731
            send(M.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
            sp = lambda az: M.MAVLink_set_position_target_local_ned_message(  # noqa: E731
                0, 1, 1, 1, ACCEL_ONLY, 0, 0, 0, 0, 0, 0, 0, 0, az, 0, 0
            )
            for _ in range(10):
                send(sp(0.0))
                time.sleep(0.01)  # deliberate pacing: a 100 Hz setpoint stream before arming
            send(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            _wait(lambda: ap.armed, "the vehicle to arm")
            # 10,000 fuzz datagrams in batches of 50, each batch with a setpoint, each taken in
            # by the vehicle before the next is sent (flow control: see the docstring).
            start = ap.counters.chunks
            datagrams = 0
            for n in range(1, N_DATAGRAMS + 1):
                s.sendto(_mutant(rng, corpus), ("127.0.0.1", local))
                datagrams += 1
                if n % 50 == 0:
                    send(sp(-1.0 if ap.position_m[2] < 3 else 0.0))
                    datagrams += 1
                    _wait(lambda d=datagrams: ap.counters.chunks - start >= d, f"the vehicle to take in {datagrams}")
            assert ap.counters.chunks - start == datagrams  # every fuzz datagram reached it
            for _ in range(20):
                send(sp(-1.0))
                time.sleep(0.01)  # deliberate pacing: a 100 Hz setpoint stream
            _wait(lambda: ap.counters.chunks - start == datagrams + 20, "the last setpoints")
            assert ap.counters.internal_errors == 0 and ap.counters.bad_data > 1000
            assert ap.armed and ap.position_m[2] > 1.0
            s.setblocking(False)  # drop the backlog of answers to the fuzz's valid queries
            try:
                while True:
                    s.recvfrom(65536)
            except BlockingIOError:
                pass
            s.settimeout(0.2)
            send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
            got_ack = False
            deadline = time.monotonic() + 3
            parser = new_codec(255, 190)
            while time.monotonic() < deadline and not got_ack:
                try:
                    data, _ = s.recvfrom(65536)
                except TimeoutError:
                    continue
                for m in parser.parse_buffer(data) or []:
                    got_ack |= m.get_type() == "COMMAND_ACK" and m.command == 512 and m.result == 0
            assert got_ack
        finally:
            s.close()
        assert bridge._task is not None and not bridge._task.done()  # the loop survived
        assert bridge.errors == 0
