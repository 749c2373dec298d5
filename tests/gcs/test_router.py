"""Many vehicles on one link and forwarding (issue 15 parts 2-3), sans-IO: bytes in, bytes out."""

from dataclasses import replace

import pytest

from swarmgcs.errors import UsageError
from swarmgcs.flight.outcome import Outcome
from swarmgcs.mavlink.codec import Codec, mavlink
from swarmgcs.mavlink.router import Forwarder, LinkPlan, LinkRouter
from swarmgcs.mission import load_mission
from swarmgcs.runtime.app import FlyOptions, resolve_links
from swarmgcs.sim.metrics import flight_metrics

from ..mission_text import hovering, short, write_variant
from .harness import InMemoryFlight
from .test_link import FakeVehicle


@pytest.fixture(scope="module")
def clear_mission(mission):
    """The tunnel without obstacles (the flights here are about links, not avoidance)."""
    return replace(mission, obstacles=replace(mission.obstacles, bands=()))


def _gcs_heartbeat(sysid=255):
    c = Codec(sysid, 190)
    return c.encode(c.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))


def _route(router: LinkRouter, port: int, data: bytes, datagram: bool = False):
    """``router.receive``, binding each vehicle whose HEARTBEAT it hands over, as the runner does
    once the vehicle's link has taken it."""
    routed = router.receive(port, data, datagram)
    for v, msg in routed:
        if v is not None and msg.get_type() == "HEARTBEAT":
            router.bind(v, port)
    return routed


def _v1(vehicle: FakeVehicle, text: str) -> bytes:
    """A MAVLink 1 frame (a v1-only radio or an old autopilot)."""
    msg = vehicle.codec.mav.statustext_encode(mavlink.MAV_SEVERITY_INFO, text.encode())
    return bytes(msg.pack(vehicle.codec.mav, force_mavlink1=True))


def test_one_stream_is_split_by_header_sysid_v1_and_v2_alike_strangers_ignored():
    """Three vehicles, a second ground station (255) and a system not in the mission (9) on one
    TCP-like stream cut at arbitrary places: each vehicle gets exactly its own messages, in order."""
    router = LinkRouter(LinkPlan.shared(["tcp:127.0.0.1:5760"], [1, 2, 3]))
    v = {s: FakeVehicle(sysid=s) for s in (1, 2, 3, 9)}
    stream = b"".join(
        [
            v[2].heartbeat(),
            _gcs_heartbeat(),
            v[1].heartbeat(),
            _v1(v[2], "v1 from 2"),
            v[9].heartbeat(),
            v[3].heartbeat(),
            v[1].text("v2 from 1"),
            _v1(v[3], "v1 from 3"),
        ]
    )
    routed = []
    for cut in range(0, len(stream), 7):  # 7-byte chunks: every frame split across reads
        routed += _route(router, 0, stream[cut : cut + 7])
    got = [(who, m.get_type(), m.get_srcSystem()) for who, m in routed]
    assert got == [
        (1, "HEARTBEAT", 2),
        (None, "HEARTBEAT", 255),
        (0, "HEARTBEAT", 1),
        (1, "STATUSTEXT", 2),
        (None, "HEARTBEAT", 9),
        (2, "HEARTBEAT", 3),
        (0, "STATUSTEXT", 1),
        (2, "STATUSTEXT", 3),
    ]
    assert router.ignored == {255: 1, 9: 1} and router.bad_frames == 0
    assert router.bound == [0, 0, 0] and router.heard[0] == {1, 2, 3, 9, 255}


def test_a_vehicle_is_bound_to_the_port_its_heartbeat_came_in_on_and_sent_to_there_only():
    router = LinkRouter(LinkPlan.shared(["udpin:127.0.0.1:14540", "udpin:127.0.0.1:14541"], [1, 2]))
    assert router.ports_of(0) == (0, 1) and router.ports_of(1) == (0, 1)  # unheard: its GCS heartbeat to both
    _route(router, 1, FakeVehicle(sysid=2).heartbeat(), datagram=True)
    assert router.ports_of(1) == (1,) and router.ports_of(0) == (0, 1)
    # the same system heard on the other port too (a second radio) is not handed over twice
    assert _route(router, 0, FakeVehicle(sysid=2).heartbeat(), datagram=True)[0][0] is None
    assert router.elsewhere == 1 and router.port_of_sysid(2) == 1 and router.port_of_sysid(1) is None


def test_a_plan_that_could_mix_vehicles_up_is_refused_naming_them():
    with pytest.raises(ValueError, match="system id 4 for two vehicles"):
        LinkPlan.shared(["udpin:127.0.0.1:14540"], [1, 4, 4])
    with pytest.raises(ValueError, match="no system id, on a port others may be heard on"):
        LinkPlan(("udpin:127.0.0.1:14540",), (0, 0), (None, 2))


def _with_sysids(mission, sysids):
    """``mission`` with ``vehicles[].sysid`` set by vehicle id."""
    return replace(mission, vehicles=tuple(replace(v, sysid=sysids.get(v.id)) for v in mission.vehicles))


def test_fewer_urls_than_vehicles_share_them_by_sysid_and_one_each_stays_as_before(mission):
    one = ("udpin:127.0.0.1:14540",)
    plan = resolve_links(mission, FlyOptions(urls=one))
    assert plan is not None and plan.urls == one and plan.ports == (None,) * 5 and plan.sysids == (1, 2, 3, 4, 5)
    five = tuple(f"udpin:127.0.0.1:{14540 + i}" for i in range(5))
    plan = resolve_links(mission, FlyOptions(urls=five))
    assert plan is not None and plan.ports == (0, 1, 2, 3, 4) and plan.sysids == (None,) * 5
    renumbered = resolve_links(_with_sysids(mission, {2: 12}), FlyOptions(urls=one))
    assert renumbered is not None and renumbered.sysids == (1, 12, 3, 4, 5)
    clash = _with_sysids(mission, {2: 4})
    with pytest.raises(UsageError, match=r"^vehicles\[\]\.sysid: udpin:127.0.0.1:14540: system id 4 for two vehicles"):
        resolve_links(clash, FlyOptions(urls=one))
    # ArduPilot SITL instances all answer as system 1: one URL each needs no distinct sysid
    same = resolve_links(_with_sysids(mission, dict.fromkeys(range(1, 6), 1)), FlyOptions(urls=five))
    assert same is not None and same.sysids == (1,) * 5
    with pytest.raises(UsageError, match="6 URLs for 5 vehicles"):
        resolve_links(mission, FlyOptions(urls=(*five, "udpin:127.0.0.1:14600")))


def test_forwarded_commands_are_dropped_unless_allowed_then_routed_by_target_system():
    router = LinkRouter(LinkPlan.shared(["udpin:127.0.0.1:14540", "udpin:127.0.0.1:14541"], [1, 2, 3]))
    _route(router, 0, FakeVehicle(sysid=1).heartbeat(), datagram=True)
    _route(router, 1, FakeVehicle(sysid=2).heartbeat(), datagram=True)
    qgc = Codec(255, 190)  # QGroundControl's ids
    to2 = qgc.encode(qgc.mav.command_long_encode(2, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    to_all = qgc.encode(qgc.mav.param_request_read_encode(0, 0, b"MAV_SYS_ID", -1))
    to3 = qgc.encode(qgc.mav.param_request_read_encode(3, 1, b"MAV_SYS_ID", -1))  # never heard
    datagram = to2 + to_all + to3 + _gcs_heartbeat()

    closed = Forwarder(router, 1)
    assert closed.incoming(0, datagram, datagram=True) == [] and closed.dropped == 4

    open_ = Forwarder(router, 1, commands=True)
    out = open_.incoming(0, datagram, datagram=True)
    assert out == [(1, to2), (0, to_all), (1, to_all)]  # as sent, not re-encoded
    assert open_.passed == 2 and open_.dropped == 2  # for a system nobody heard; a heartbeat


def test_the_vehicles_traffic_is_forwarded_as_received_in_whole_frames_under_the_mtu():
    frames = [FakeVehicle(sysid=1).heartbeat(), FakeVehicle(sysid=2).text("hi")] * 40  # a 4 kB TCP read
    chunks = Forwarder.outgoing(Codec().decode(b"".join(frames)))
    assert b"".join(chunks) == b"".join(frames) and max(map(len, chunks)) <= 1400
    decoded = [m for c in chunks for m in Codec().decode(c, datagram=True)]  # each chunk whole on its own
    assert [(m.get_type(), m.get_srcSystem()) for m in decoded] == [("HEARTBEAT", 1), ("STATUSTEXT", 2)] * 40


def test_a_swarm_on_one_link_flies_to_formation_then_lands_when_stopped(clear_mission):
    """Five emulated vehicles behind one port (the emulator's one-port mode, in memory): every
    message they send reaches the ground station's port 0, every vehicle hears all it sends. Each
    is armed, takes off, stages and forms up on its own commands, then lands on the safe stop.
    (The whole clear mission this way completes too, reaching the goal: 144 sim s, 40 s wall on
    the loaded 2-core box, too long for the suite's budget.)"""
    f = InMemoryFlight(clear_mission, one_link=True)
    f.run(120, until=lambda f: f.runner.phase.value == "formation" and f.runner.ticks >= 25)
    assert f.phases() == ["connect", "preflight", "configure", "launch", "staging", "formation"], f.runner.error
    sysids = [e["sysid"] for k, _, e in f.events if k == "autopilot"]
    assert sysids == [1, 2, 3, 4, 5]
    assert all(not ap.landed and ap.armed for ap in f.sim.vehicles)
    # each vehicle flew on its own setpoints: each is near its own staging point's height
    pairs = zip(f.sim.vehicles, clear_mission.vehicles, strict=True)
    assert all(abs(ap.position_true[2] - v.staging_m[2]) < 3.0 for ap, v in pairs)
    f.runner.interrupt()
    f.run(5)
    assert f.runner.done and f.runner.outcome is Outcome.INTERRUPTED
    # every vehicle got its own safe stop, addressed to it on the shared link, and is landing
    for v in clear_mission.vehicles:
        cmds = [e["command"] for k, _, e in f.events if k == "command" and e["vehicle"] == v.id]
        assert cmds[-2:] == ["DO_SET_MODE HOLD", "DO_SET_MODE LAND"]
    assert [ap.mode_name for ap in f.sim.vehicles] == ["AUTO.LAND"] * 5


def test_a_swarm_on_one_link_flies_the_mission_to_the_goal_with_no_contact(tmp_path):
    """The mission flown with every vehicle behind one port, to the goal: the tunnel's first half
    with its five obstacles, holding there (tests/mission_text.py; the whole mission this way took
    40 s of wall time on the loaded box, beyond the suite's budget)."""
    mission = load_mission(write_variant(tmp_path, "short.yaml", short, hovering))
    f = InMemoryFlight(mission, seed=42, one_link=True)
    f.run(200)
    r = f.runner
    assert r.outcome is Outcome.COMPLETED and r.reached_goal, r.error
    assert f.phases() == ["connect", "preflight", "configure", "launch", "staging", "formation", "finish"]
    m = flight_metrics(r.trajectory, f.world, True, r.formation_time_s, 0.0)
    assert m["collisions"]["total"] == 0 and m["setpoint_rate_hz"] <= 10.0
    assert not any(ap.crashed for ap in f.sim.vehicles)
    assert [ap.mode_name for ap in f.sim.vehicles] == ["AUTO.LOITER"] * 5  # holding at the goal


def test_on_one_link_a_silent_vehicle_fails_the_connect_naming_its_sysid(clear_mission):
    f = InMemoryFlight(clear_mission, one_link=True)
    f.downlink_alive[2] = False
    f.run(30)
    assert f.runner.outcome is Outcome.CONNECT_FAILED
    assert f.runner.error == "no heartbeat within 15 s from: sysid 3 (mem:px4 heard 1, 2, 4, 5)"


def test_an_agent_on_a_shared_stream_picks_its_own_sysid_out_of_it(mission):
    """``swarmgcs agent --id 2 --connect URL`` where URL carries every vehicle (a mesh radio):
    it binds to system 2, ignores the others (no "several vehicles" refusal) and addresses its
    commands to 2."""
    from swarmgcs.bus.memory import InMemoryNetwork
    from swarmgcs.flight.agent import AgentRunner

    ids = [v.id for v in mission.vehicles]
    net = InMemoryNetwork(mission.bus.swarm, ids, mission.bus.stale_s)
    runner = AgentRunner(mission, mission.build_world(None), "udpin:127.0.0.1:14540", 2, net.endpoint(2))
    vehicles = [FakeVehicle(sysid=s) for s in (1, 3, 2, 4)]
    for t in range(3):
        runner.receive(0, b"".join(v.heartbeat() for v in vehicles), float(t), datagram=True)
        runner.step(float(t))
    link = runner.links[0]
    assert link.target == (2, 1) and runner.phase.value == "preflight" and runner.error is None
    sent = [m for _, data in runner.take_outgoing() for m in Codec().decode(data)]
    targets = {m.target_system for m in sent if m.get_type() == "COMMAND_LONG"}
    assert targets == {2}


def test_a_signed_swarm_on_one_link_checks_every_vehicles_signatures_on_its_own_link(clear_mission):
    """Signing (part 1) through a shared link: each vehicle's frames are checked by its own
    link's signing state, so the swarm connects signed with ``require_signed``, and an unsigned
    position claiming to be vehicle 2 is dropped and counted on vehicle 2's link."""
    from swarmgcs.flight.runner import FlightRunner
    from swarmgcs.mavlink.signing import SigningConfig, key_from_passphrase, timestamp_units

    key, wall0 = key_from_passphrase("correct horse battery staple"), 1_800_000_000.0
    f = InMemoryFlight(clear_mission, one_link=True)
    for ap in f.sim.vehicles:  # keyed already, as if provisioned earlier
        ap.signing.setup(key, timestamp_units(wall0))
    events = f.events
    f.runner = FlightRunner(
        clear_mission,
        f.world,
        f.runner.router.plan,
        lambda k, t, **e: events.append((k, t, e)),
        signing=SigningConfig(key, wall0, require_signed=True),
    )
    step = f.step

    def signed_step() -> None:
        f.runner.set_wall_time(wall0 + f.now_s)
        step()

    f.step = signed_step
    f.run(30, until=lambda f: f.runner.phase.value == "launch")
    assert f.runner.phase.value == "launch" and f.now_s > 1.0, f.runner.error
    links = f.runner.links
    assert all(lk.signing is not None and lk.signing.counters.signed > 0 for lk in links)
    assert [lk.signing.link_id for lk in links] == [0, 1, 2, 3, 4]
    before = links[1].telemetry.position_ned.copy()
    forger = FakeVehicle(sysid=2)
    forged = forger.codec.encode(forger.codec.mav.local_position_ned_encode(0, 99.0, 99.0, -99.0, 0, 0, 0))
    dropped = links[1].signing.counters.dropped
    assert f.runner.receive(0, forged, f.now_s, datagram=True) == []
    assert links[1].signing.counters.dropped == dropped + 1
    assert (links[1].telemetry.position_ned == before).all()
