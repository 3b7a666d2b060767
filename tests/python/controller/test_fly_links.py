"""Links on the wire: one `udpin` port shared by the whole swarm (the peer table routes each
command to its own vehicle), MAVLink 1 accepted in and MAVLink 2 sent out, MAVLink 2 signing."""

from __future__ import annotations

import json
import socket

import pytest

from conftest import AGENT_ALTITUDES, AGENT_BASES, FRAME, TARGET_BASES, launch_swarmctl, write_mission
from fake_vehicle import FakeVehicle, mavlink, mavutil

MAVLINK1_STX, MAVLINK2_STX = 0xFE, 0xFD
KEY = bytes(range(1, 33))


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def fly(swarmctl_bin, tmp, agents, targets, *args, **mission_options):
    mission = write_mission(
        tmp / "mission.yaml",
        [(a.sysid, a.link, AGENT_BASES[i], AGENT_ALTITUDES[i]) for i, a in enumerate(agents)],
        [(t.sysid, t.link) for t in targets],
        **mission_options,
    )
    run = launch_swarmctl(swarmctl_bin, mission, tmp / "run", tmp, *args)
    rc = run.wait(timeout=120)
    report_path = run.run_dir / "report.json"
    return run, rc, json.loads(report_path.read_text()) if report_path.exists() else {}


@pytest.fixture(scope="module")
def shared_port_flight(swarmctl_bin, tmp_path_factory):
    """Three agents and both targets behind one swarmctl `udpin` port; agent 2 speaks MAVLink 1."""
    tmp = tmp_path_factory.mktemp("shared")
    port = free_udp_port()
    agents = [FakeVehicle(i + 1, FRAME, AGENT_BASES[i], gcs_port=port, mavlink1=(i == 1)) for i in range(3)]
    targets = [FakeVehicle(101 + k, FRAME, TARGET_BASES[k], role="target", gcs_port=port) for k in range(2)]
    fleet = agents + targets
    try:
        mission = write_mission(
            tmp / "mission.yaml",
            [(a.sysid, a.link, AGENT_BASES[i], AGENT_ALTITUDES[i]) for i, a in enumerate(agents)],
            [(t.sysid, t.link) for t in targets],
            decision_period_s=0.3, episode_steps=6,
        )
        run = launch_swarmctl(swarmctl_bin, mission, tmp / "run", tmp)
        # The vehicles speak first: whatever they send before swarmctl has bound the port is
        # lost, as on a real network, and they go on sending.
        for v in fleet:
            v.start()
        rc = run.wait(timeout=120)
        report_path = run.run_dir / "report.json"
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
        yield fleet, run, rc, report
    finally:
        for v in fleet:
            v.stop()


def test_a_swarm_behind_one_udpin_port_flies_the_mission(shared_port_flight):
    fleet, run, rc, report = shared_port_flight
    assert rc == 0, run.stderr
    assert report["decisions"] == 6
    for a in fleet[:3]:
        assert a.received("SET_POSITION_TARGET_GLOBAL_INT"), f"vehicle {a.sysid} never came under swarm control"
        assert not a.armed and a.on_ground, f"vehicle {a.sysid} was left flying"


def test_on_a_shared_port_every_command_reaches_only_the_vehicle_it_is_for(shared_port_flight):
    fleet, run, rc, report = shared_port_flight
    for v in fleet:
        addressed = v.received("COMMAND_LONG") + v.received("SET_POSITION_TARGET_GLOBAL_INT")
        assert addressed or v.role == "target"
        strays = [(r.type, r.msg.target_system) for r in addressed if r.msg.target_system != v.sysid]
        assert not strays, f"vehicle {v.sysid} received frames meant for others: {strays[:5]}"
        # The GCS heartbeat goes to every peer.
        assert len(v.received("HEARTBEAT")) >= 3


def test_a_vehicle_speaking_mavlink_1_is_flown_like_the_others(shared_port_flight):
    fleet, run, rc, report = shared_port_flight
    v1 = fleet[1]
    # It really spoke MAVLink 1 (the .tlog keeps every frame as it came).
    log = mavutil.mavlink_connection(str(next(run.run_dir.glob("*.tlog"))), dialect="ardupilotmega")
    versions = set()
    while (m := log.recv_match()) is not None:
        if m.get_type() != "BAD_DATA" and m.get_srcSystem() == v1.sysid:
            versions.add(m.get_msgbuf()[0])
    log.close()
    assert versions == {MAVLINK1_STX}, versions
    assert v1.commands(mavlink.MAV_CMD_NAV_TAKEOFF) and v1.received("SET_POSITION_TARGET_GLOBAL_INT")
    assert next(v for v in report["vehicles"] if v["sysid"] == 2)["final_phase"] == "landed"


def test_swarmctl_sends_mavlink_2_only(shared_port_flight):
    fleet, run, rc, report = shared_port_flight
    for v in fleet:
        versions = {r.msg.get_msgbuf()[0] for r in v.received()}
        assert versions == {MAVLINK2_STX}, (v.sysid, versions)


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "swarm.key"
    path.write_bytes(KEY)
    return path


def test_with_a_signing_key_every_frame_is_signed_and_a_signed_swarm_flies(swarmctl_bin, tmp_path, key_file):
    agents = [FakeVehicle(i + 1, FRAME, AGENT_BASES[i], signing_key=KEY).start() for i in range(3)]
    targets = [FakeVehicle(101 + k, FRAME, TARGET_BASES[k], role="target", signing_key=KEY).start() for k in range(2)]
    try:
        run, rc, report = fly(swarmctl_bin, tmp_path, agents, targets, "--signing-key", str(key_file), episode_steps=4)
        assert rc == 0, run.stderr
        assert report["rejected_signing"] == 0
        for v in agents + targets:
            got = v.received()
            # pymavlink checked every signature with the key: nothing unsigned or badly signed came.
            assert got and v.bad_frames == 0, (v.sysid, v.bad_frames)
            assert all(r.msg._signed for r in got), v.sysid
        for a in agents:
            assert a.received("SET_POSITION_TARGET_GLOBAL_INT") and not a.armed and a.on_ground
    finally:
        for v in agents + targets:
            v.stop()


def test_with_a_signing_key_an_unsigned_vehicle_is_never_heard(swarmctl_bin, tmp_path, key_file):
    agents = [FakeVehicle(i + 1, FRAME, AGENT_BASES[i], signing_key=KEY if i < 2 else None).start() for i in range(3)]
    targets = [FakeVehicle(101 + k, FRAME, TARGET_BASES[k], role="target", signing_key=KEY).start() for k in range(2)]
    try:
        run, rc, report = fly(swarmctl_bin, tmp_path, agents, targets, "--signing-key", str(key_file), "--preflight-timeout", "2")
        assert rc == 4, run.stderr
        # Heard, and refused: the message says so, and why.
        assert "sysid 3 (never heard: " in run.stderr and "refused by signing" in run.stderr, run.stderr
        assert "unsigned: is signing set up on the vehicle?" in run.stderr, run.stderr
        assert report["rejected_signing"] > 0
        assert report["rejected_signing_by_reason"]["unsigned"] == report["rejected_signing"]
        assert not agents[2].commands(mavlink.MAV_CMD_DO_SET_MODE)
    finally:
        for v in agents + targets:
            v.stop()
