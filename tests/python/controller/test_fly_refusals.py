"""Runs that must not fly: the documented exit code, a message that says why, and no
frame on the wire (or, for preflight, no vehicle armed).

Exit codes (src/main.rs): 2 invalid input, 3 policy load failure, 4 preflight refused,
5 link failure.
"""

from __future__ import annotations

import socket
import time

from conftest import AGENT_ALTITUDES, AGENT_BASES, FRAME, TARGET_BASES, write_mission
from fake_vehicle import FakeVehicle, mavlink

# Time for a stray datagram to arrive after swarmctl has exited.
SETTLE_S = 0.5


def closed_tcp_port() -> int:
    """A loopback port nothing listens on (bound, then closed, so the OS will not reuse it at once)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def vehicles(n_agents=2, agent_options=None):
    agent_options = agent_options or {}
    agents = [FakeVehicle(i + 1, FRAME, AGENT_BASES[i], **agent_options.get(i + 1, {})).start() for i in range(n_agents)]
    targets = [FakeVehicle(101 + k, FRAME, TARGET_BASES[k], role="target").start() for k in range(2)]
    return agents, targets


def mission_for(path, agents, targets, agent_links=None, **options):
    links = agent_links or [a.link for a in agents]
    return write_mission(
        path,
        [(a.sysid, link, AGENT_BASES[i], AGENT_ALTITUDES[i]) for i, (a, link) in enumerate(zip(agents, links))],
        [(t.sysid, t.link) for t in targets],
        **options,
    )


def assert_nothing_sent(fleet):
    time.sleep(SETTLE_S)
    for v in fleet:
        got = v.received()
        assert not got, f"vehicle {v.sysid} received {[r.type for r in got][:5]}"


def test_a_bad_mission_exits_2_naming_the_field_and_sends_nothing(launch, tmp_path):
    agents, targets = vehicles()
    try:
        mission = mission_for(tmp_path / "mission.yaml", agents, targets)
        # agents[1] flies above the geofence's ceiling (60 m).
        text = mission.read_text().replace("altitude_m: 25.0", "altitude_m: 500.0")
        mission.write_text(text)
        line = next(i for i, l in enumerate(text.splitlines(), 1) if "altitude_m: 500.0" in l)
        run = launch(mission)
        assert run.wait(timeout=30) == 2, run.stderr
        # FILE:LINE:COLUMN, then what is wrong and what would be accepted.
        assert f"{mission}:{line}:" in run.stderr, run.stderr
        assert "altitude 500 m" in run.stderr and "10..=60 m" in run.stderr, run.stderr
        assert_nothing_sent(agents + targets)
        assert not run.run_dir.exists()
    finally:
        for v in agents + targets:
            v.stop()


def test_a_missing_policy_exits_3_and_sends_nothing(launch, tmp_path):
    agents, targets = vehicles()
    try:
        mission = mission_for(tmp_path / "mission.yaml", agents, targets)
        run = launch(mission, "--policy", "/nonexistent")
        assert run.wait(timeout=30) == 3, run.stderr
        assert "/nonexistent" in run.stderr, run.stderr
        assert_nothing_sent(agents + targets)
    finally:
        for v in agents + targets:
            v.stop()


def test_an_unreachable_link_exits_5_and_sends_nothing_on_the_links_already_open(launch, tmp_path):
    agents, targets = vehicles()
    try:
        port = closed_tcp_port()
        # agents[0]'s udpout link opens fine, agents[1]'s TCP connection is refused.
        mission = mission_for(tmp_path / "mission.yaml", agents, targets, agent_links=[agents[0].link, f"tcp:127.0.0.1:{port}"])
        run = launch(mission)
        assert run.wait(timeout=30) == 5, run.stderr
        assert f"tcp:127.0.0.1:{port}" in run.stderr, run.stderr
        assert_nothing_sent(agents + targets)
    finally:
        for v in agents + targets:
            v.stop()


def test_a_vehicle_that_never_answers_is_refused_at_preflight_with_exit_4_naming_it(launch, tmp_path):
    agents, targets = vehicles(agent_options={2: {"silent": True}})
    try:
        mission = mission_for(tmp_path / "mission.yaml", agents, targets)
        started = time.monotonic()
        run = launch(mission, "--preflight-timeout", "2")
        assert run.wait(timeout=60) == 4, run.stderr
        assert time.monotonic() - started >= 2.0
        assert "preflight refused" in run.stderr and "sysid 2 (never heard)" in run.stderr, run.stderr
        assert "sysid 1 " not in run.stderr, run.stderr
        # Nobody flew: no arming, no takeoff, no position target reached any vehicle.
        for v in agents + targets:
            assert not [r for r in v.commands() if r.msg.command in (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF)]
            assert not v.received("SET_POSITION_TARGET_GLOBAL_INT")
            assert not v.armed
        # The vehicle heard nothing from but the GCS heartbeat.
        assert {r.type for r in agents[1].received()} <= {"HEARTBEAT"}
    finally:
        for v in agents + targets:
            v.stop()
