"""MAVLink 2 signing in the ground station (issue 15 part 1), against the emulator in memory.

One short signed flight (one vehicle, a 15 m tunnel at 6 m: about 55 s of simulated time) is
flown once for the module with ``--require-signed``; at the formation phase a third party sends
the vehicle unsigned and wrongly keyed commands, one of our own signed commands is replayed to
it, and forged, unsigned and replayed telemetry is fed to the ground station. The tests read
what happened. Provisioning and a refused connection fly only their first seconds.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, replace

import pytest

from sitl_bridge.mav import mavlink as M
from sitl_bridge.mav import new_codec
from swarmgcs.cli.main import main
from swarmgcs.flight.outcome import Outcome
from swarmgcs.flight.runner import FlightRunner
from swarmgcs.mavlink.signing import SigningConfig, for_log, key_from_passphrase, timestamp_units
from swarmgcs.mission import load_mission
from swarmgcs.runtime.keyfile import signing_from

from ..conftest import TUNNEL_YAML
from .harness import InMemoryFlight

PASSPHRASE = "correct horse battery staple"
KEY = key_from_passphrase(PASSPHRASE)
#: The wall clock these flights pretend to start at (UTC s: 2027-01-15), the signing epoch's side.
WALL0 = 1_800_000_000.0
NAV_LAND, ARM_DISARM, FORCE = 21, 400, 21196


def short_mission(mission):
    """One vehicle (id 1, its own leader) through a clear 15 m tunnel at 6 m: a whole flight, cheap."""
    v = mission.vehicles[mission.leader_index]
    v = replace(v, id=1, staging_m=(v.staging_m[0], v.staging_m[1], 6.0))
    t = replace(mission.tunnel, start_m=(10.0, 0.0, 6.0), end_m=(25.0, 0.0, 6.0), bend_m=0.0)
    return replace(
        mission,
        vehicles=(v,),
        formation=replace(mission.formation, leader_id=1),
        obstacles=replace(mission.obstacles, bands=()),
        tunnel=replace(t, base_radius_m=8.0, min_radius_m=6.0),
    )


class SignedFlight(InMemoryFlight):
    """The in-memory flight with signing: the runner signs (``signing``), the emulated vehicles
    hold the key already (``keyed``, as if provisioned earlier), the wall clock is WALL0 + sim time;
    every packet each way is kept (``sent``, ``received``)."""

    def __init__(self, mission, signing: SigningConfig, keyed: bool = True, **kw) -> None:
        super().__init__(mission, **kw)
        if keyed:
            for ap in self.sim.vehicles:
                ap.signing.setup(KEY, timestamp_units(WALL0))
        self.runner = FlightRunner(
            mission, self.world, self.runner.names, lambda k, t, **f: self.events.append((k, t, f)), signing=signing
        )
        self.sent: list[tuple[int, bytes]] = []
        self.received: list[tuple[int, bytes]] = []
        take, receive = self.runner.take_outgoing, self.runner.receive

        def take_outgoing():
            out = take()
            self.sent.extend(out)
            return out

        def on_receive(i, data, now_s, datagram=False):
            self.received.append((i, data))
            return receive(i, data, now_s, datagram)

        self.runner.take_outgoing = take_outgoing  # type: ignore[method-assign]
        self.runner.receive = on_receive  # type: ignore[method-assign]

    def step(self) -> None:
        self.runner.set_wall_time(WALL0 + self.sim.now_s)
        super().step()


def _types(out) -> list[str]:
    """The message types in the emulator's replies (parsed keyless: signatures are not checked)."""
    codec = new_codec(255, 190)
    return [m.get_type() for _, _, data in out for m in codec.parse_buffer(data) or []]


def _msgid(frame: bytes) -> int:
    return frame[7] | (frame[8] << 8) | (frame[9] << 16)


def _signature(frame: bytes) -> tuple[int, int]:
    """(link id, timestamp) of a signed MAVLink 2 frame."""
    tlow, thigh = struct.unpack("<IH", frame[-12:-6])
    return frame[-13], tlow + (thigh << 32)


@dataclass
class Seen:
    """What the module's signed flight did, for the tests to read."""

    flight: SignedFlight
    attacks: dict[str, list[str]] = field(default_factory=dict)  #: attack -> the vehicle's replies
    vehicle_counts: dict[str, tuple[int, int]] = field(default_factory=dict)  #: after each attack
    mode_armed: tuple[str, bool] = ("", False)  #: the vehicle's mode and arming after the attacks
    gcs_counts: dict[str, dict[str, int]] = field(default_factory=dict)  #: the GCS link's, after each
    position_after: tuple[float, ...] = ()


def _attack_the_vehicle(f: SignedFlight, seen: Seen) -> None:
    ap = f.sim.vehicles[0]
    stranger = new_codec(254, 190)  # a third party on the radio channel: another GCS's ids
    forger = new_codec(255, 190)  # our ids, the wrong key
    forger.signing.secret_key = b"\x01" * 32
    forger.signing.link_id = 0
    forger.signing.timestamp = timestamp_units(WALL0 + f.now_s) + 10**6
    forger.signing.sign_outgoing = True
    ours = [d for _, d in f.sent if _msgid(d) == M.MAVLINK_MSG_ID_COMMAND_LONG]
    attacks = {
        "unsigned land": M.MAVLink_command_long_message(1, 1, NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(stranger),
        "forged disarm": M.MAVLink_command_long_message(1, 1, ARM_DISARM, 0, 0, FORCE, 0, 0, 0, 0, 0).pack(forger),
        "replayed command": ours[-1],  # our own last command, signed with the key, sent again
    }
    for name, data in attacks.items():
        seen.attacks[name] = _types(f.sim.receive(0, data, 0))
        seen.vehicle_counts[name] = (ap.counters.unsigned_rejected, ap.counters.bad_signature)
    seen.mode_armed = (ap.mode_name, ap.armed)


def _attack_the_ground_station(f: SignedFlight, seen: Seen) -> None:
    link = f.runner.links[0]
    before = tuple(link.telemetry.position_ned)  # type: ignore[arg-type]
    spoof = new_codec(1, 1)  # the vehicle's ids
    far = M.MAVLink_local_position_ned_message(10**7, 1000.0, 1000.0, -50.0, 0, 0, 0)
    forger = new_codec(1, 1)
    forger.signing.secret_key = b"\x02" * 32
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = timestamp_units(WALL0 + f.now_s) + 10**6
    old = next(d for _, d in f.received if d[2] & M.MAVLINK_IFLAG_SIGNED)  # the vehicle's own, long ago
    for name, data in (("unsigned", far.pack(spoof)), ("forged", far.pack(forger)), ("replayed", old)):
        f.runner.receive(0, data, f.now_s, datagram=True)
        seen.gcs_counts[name] = link.signing.counters.as_dict()  # type: ignore[union-attr]
    seen.position_after = tuple(link.telemetry.position_ned)  # type: ignore[arg-type]
    assert seen.position_after == before  # nothing forged was believed (checked again in a test)


@pytest.fixture(scope="module")
def signed_flight(mission) -> Seen:
    f = SignedFlight(short_mission(mission), SigningConfig(KEY, WALL0, require_signed=True))
    seen = Seen(f)
    f.run(120, until=lambda fl: fl.runner.phase == "formation")
    _attack_the_vehicle(f, seen)
    _attack_the_ground_station(f, seen)
    f.run(200)
    return seen


@pytest.mark.slow
def test_a_signed_flight_with_required_signatures_completes(signed_flight):
    f = signed_flight.flight
    r = f.runner
    assert r.done and r.outcome is Outcome.COMPLETED, r.error
    assert f.phases() == ["connect", "preflight", "configure", "launch", "staging", "formation", "finish"]
    ap = f.sim.vehicles[0]
    assert ap.landed and not ap.armed and not ap.crashed
    # every packet the vehicle sent was signed with the key: the ground station dropped none of
    # its own traffic, only the three forgeries fed to it
    counts = [e["vehicles"]["1"] for k, _, e in f.events if k == "signing"]
    assert len(counts) == 1 and counts[0]["dropped"] == 3 and counts[0]["signed"] > 1000


@pytest.mark.slow
def test_every_packet_the_ground_station_sends_is_signed_with_its_link_id_and_rising_timestamps(signed_flight):
    sent = [d for _, d in signed_flight.flight.sent]
    assert len(sent) > 200 and all(d[2] & M.MAVLINK_IFLAG_SIGNED for d in sent)
    sigs = [_signature(d) for d in sent]
    assert {link for link, _ in sigs} == {0}
    stamps = [t for _, t in sigs]
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))  # never backwards, never equal
    # on the wall clock (10 µs since 2015), not behind it: the last is within the flight's end
    assert stamps[0] >= timestamp_units(WALL0)
    assert stamps[-1] >= timestamp_units(WALL0 + signed_flight.flight.now_s - 1.0)


@pytest.mark.slow
def test_the_signed_vehicle_refuses_a_third_partys_commands_and_a_replay(signed_flight):
    s = signed_flight
    # no COMMAND_ACK: none of them was acted on, and each was counted as it should be
    assert all("COMMAND_ACK" not in replies for replies in s.attacks.values()), s.attacks
    assert s.vehicle_counts["unsigned land"] == (1, 0)
    assert s.vehicle_counts["forged disarm"] == (1, 1)
    assert s.vehicle_counts["replayed command"] == (1, 2)  # the emulator counts replays as bad
    mode, armed = s.mode_armed
    assert armed and mode != "AUTO.LAND"  # still flying the mission, not landing nor disarmed


@pytest.mark.slow
def test_with_require_signed_the_ground_station_drops_and_counts_forged_telemetry(signed_flight):
    c = signed_flight.gcs_counts
    assert (c["unsigned"]["unsigned"], c["unsigned"]["dropped"]) == (1, 1)
    assert (c["forged"]["bad_signature"], c["forged"]["dropped"]) == (1, 2)
    assert (c["replayed"]["replayed"], c["replayed"]["dropped"]) == (1, 3)
    assert signed_flight.position_after[0] != 1000.0
    # said in the events at once, the two that followed in the same instant a second later (at
    # most one event a second: an attack must not flood the log), all in the summary at the end
    drops = [(t, e) for k, t, e in signed_flight.flight.events if k == "signing_dropped"]
    assert [(e["vehicle"], e["unsigned"], e["dropped"]) for _, e in drops] == [(1, 1, 1), (1, 1, 3)]
    assert drops[1][0] - drops[0][0] == pytest.approx(1.0, abs=0.1)


def test_provisioning_keys_each_vehicle_then_the_links_require_signatures(mission):
    clear = replace(mission, obstacles=replace(mission.obstacles, bands=()))
    cfg = SigningConfig(KEY, WALL0, require_signed=True, provision=True)
    f = SignedFlight(clear, cfg, keyed=False)
    f.run(20, until=lambda fl: "configure" in fl.phases())
    assert "configure" in f.phases(), f.runner.error
    n = len(clear.vehicles)
    assert sorted(e["vehicle"] for k, _, e in f.events if k == "signing_provisioned") == [v.id for v in clear.vehicles]
    for i, ap in enumerate(f.sim.vehicles):
        assert ap.signing.key == KEY
        # one stream per link: the vehicle heard our link i as link id i (the spec's link ids)
        assert set(ap.links[0].codec.signing.stream_timestamps) == {(i, 255, 190)}
    assert all(lk.signing.enforcing for lk in f.runner.links)
    # the key was never logged: SETUP_SIGNING went out (each vehicle got one or more) but no
    # tlog would keep it
    setups = [d for _, d in f.sent if _msgid(d) == M.MAVLINK_MSG_ID_SETUP_SIGNING]
    assert len(setups) >= n and all(for_log(d) is None for d in setups)


def test_provisioning_a_vehicle_keyed_with_another_key_fails_naming_it(mission):
    other = b"\x03" * 32
    f = SignedFlight(
        short_mission(mission), SigningConfig(KEY, WALL0, require_signed=True, provision=True), keyed=False
    )
    f.sim.vehicles[0].signing.setup(other, timestamp_units(WALL0))
    f.run(30)
    r = f.runner
    assert r.outcome is Outcome.CONNECT_FAILED
    assert r.error.startswith("no signed heartbeat within 5 s of SETUP_SIGNING from: mem:px4:1 (")
    ap = f.sim.vehicles[0]
    assert ap.signing.key == other and ap.counters.bad_signature >= 5  # our setups, refused
    assert not ap.armed and "preflight" not in f.phases()


def test_without_require_signed_an_unkeyed_vehicle_is_flown_and_its_unsigned_traffic_counted(mission):
    f = SignedFlight(short_mission(mission), SigningConfig(KEY, WALL0), keyed=False)
    f.run(30, until=lambda fl: "launch" in fl.phases())
    assert "launch" in f.phases(), f.runner.error
    c = f.runner.links[0].signing.counters
    assert c.unsigned > 10 and c.signed == 0 and c.dropped == 0
    assert f.sim.vehicles[0].counters.unsigned_rejected == 0  # an unkeyed vehicle takes signed packets


def test_require_signed_against_unkeyed_vehicles_fails_to_connect_saying_why(mission):
    m = replace(short_mission(mission), autopilot=replace(mission.autopilot, connect_timeout_s=3.0))
    f = SignedFlight(m, SigningConfig(KEY, WALL0, require_signed=True), keyed=False)
    f.run(30)
    r = f.runner
    assert r.outcome is Outcome.CONNECT_FAILED
    assert r.error.startswith("no heartbeat within 3 s from: mem:px4:1 (")
    assert "dropped as unsigned or not signed with our key" in r.error and "--provision-signing" in r.error
    assert not f.sim.vehicles[0].armed


def test_a_tlog_keeps_signed_packets_without_their_signature():
    ours = new_codec(255, 190)
    ours.signing.secret_key = KEY
    ours.signing.sign_outgoing = True
    ours.signing.timestamp = timestamp_units(WALL0)
    frame = M.MAVLink_command_long_message(1, 1, NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(ours)
    kept = for_log(frame)
    assert kept is not None and len(kept) == len(frame) - 13 and not kept[2] & M.MAVLINK_IFLAG_SIGNED
    msgs = new_codec(1, 1).parse_buffer(kept)  # a keyless reader (mavlogdump) decodes it: the CRC holds
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"] and msgs[0].command == NAV_LAND
    unsigned = M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(new_codec(255, 190))
    assert for_log(unsigned) == unsigned


def test_the_key_is_the_sha256_of_the_passphrase_as_mavproxy_and_qgc_derive_it():
    # SHA-256("abcdefgh"), computed apart (sha256sum): the passphrase's ASCII bytes, no newline
    assert key_from_passphrase("abcdefgh").hex() == "9c56cc51b374c3ba189210d5b6d4bf57790d351c96c47c02190ecf1e430635ab"


def test_the_missions_signing_section_names_a_key_file_beside_it(tmp_path):
    (tmp_path / "swarm.key").write_text(PASSPHRASE + "\n")
    text = TUNNEL_YAML.read_text() + "\nsigning:\n  key_file: swarm.key\n  require_signed: true\n"
    path = tmp_path / "signed.yaml"
    path.write_text(text)
    mission = load_mission(path)
    cfg = signing_from(mission, path, None, False, False, WALL0)
    assert cfg is not None and cfg.key == KEY and cfg.require_signed and not cfg.provision
    assert "key=" not in repr(cfg)  # the key never shows in a log line or a traceback
    assert signing_from(load_mission(TUNNEL_YAML), TUNNEL_YAML, None, False, False, WALL0) is None


@pytest.mark.parametrize(
    ("content", "said"),
    [
        (None, "cannot read it"),
        (b"", "the passphrase is empty"),
        (b"short\n", "the passphrase has 5 characters; use 8 to 64"),
        (b"first line\nsecond line\n", "2 lines; the file holds one passphrase line"),
        (bytes(range(32)), "not a text file"),
        ("pässwort-lang".encode(), "not a text file"),
    ],
    ids=["missing", "empty", "short", "two-lines", "raw-bytes", "not-ascii"],
)
def test_a_bad_key_file_is_one_line_naming_it(tmp_path, capsys, content, said):
    key = tmp_path / "swarm.key"
    if content is not None:
        key.write_bytes(content)
    status = main(["fly", str(TUNNEL_YAML), "--signing-key", str(key), "--quiet"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith(f"swarmgcs: {key}: signing key: ") and said in err


def test_require_signed_without_a_key_is_refused(capsys):
    assert main(["agent", str(TUNNEL_YAML), "--id", "1", "--require-signed"]) == 2
    assert capsys.readouterr().err == (
        "swarmgcs: --require-signed: needs a key (--signing-key FILE or the mission's signing.key_file)\n"
    )


def test_the_wall_clock_going_back_never_takes_the_timestamps_back():
    from swarmgcs.mavlink.link import VehicleLink

    link = VehicleLink("mem:1", load_mission(TUNNEL_YAML).origin.geo(), signing=SigningConfig(KEY, WALL0), link_id=7)
    link.poll(0.0)  # the GCS heartbeat
    link.set_wall_time(WALL0 + 10.0)
    link.poll(1.0)
    link.set_wall_time(WALL0 - 3600.0)  # NTP stepped the clock back an hour
    link.poll(2.0)
    sigs = [_signature(d) for d in link.take_outgoing()]
    assert [s[0] for s in sigs] == [7, 7, 7]
    t = [s[1] for s in sigs]
    assert t[0] == timestamp_units(WALL0) and t[1] == timestamp_units(WALL0 + 10.0) and t[2] == t[1] + 1


def test_the_key_file_path_in_the_mission_is_not_required_to_exist_until_used(tmp_path):
    """A mission naming a key file loads without it (sim and bench never sign); fly reads it."""
    text = TUNNEL_YAML.read_text() + "\nsigning:\n  key_file: nowhere.key\n"
    path = tmp_path / "m.yaml"
    path.write_text(text)
    mission = load_mission(path)
    assert mission.signing.key_file == "nowhere.key"
    with pytest.raises(Exception, match=r"nowhere\.key: signing key: cannot read it"):
        signing_from(mission, path, None, False, False, WALL0)


def test_an_agent_signs_with_its_vehicles_mission_index_as_link_id(mission):
    """Agents sharing a radio: vehicle 4's agent is stream (link 3, 255, 190), not link 0."""
    from swarmgcs.bus.memory import InMemoryNetwork
    from swarmgcs.flight.agent import AgentRunner

    ids = [v.id for v in mission.vehicles]
    net = InMemoryNetwork(mission.bus.swarm, ids, mission.bus.stale_s)
    runner = AgentRunner(
        mission, mission.build_world(42), "mem:px4:4", 4, net.endpoint(4), signing=SigningConfig(KEY, WALL0)
    )
    runner.set_wall_time(WALL0)
    runner.step(0.0)
    sent = [d for _, d in runner.take_outgoing()]
    assert sent and {_signature(d)[0] for d in sent} == {ids.index(4)}
