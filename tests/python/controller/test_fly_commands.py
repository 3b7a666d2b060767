"""Commands on the wire: tracked to their COMMAND_ACK, retried with `confirmation`
incremented when the ACK is lost, IN_PROGRESS honoured, and a vehicle that never answers
reported without holding up the others."""

from __future__ import annotations

import json
import time

import pytest

from conftest import launch_swarmctl, start_swarm
from fake_vehicle import LAND, RTL, mavlink

ACK_TIMEOUT_S = 1.5
RETRIES = 5
LAUNCH_COMMANDS = {
    "DO_SET_MODE": mavlink.MAV_CMD_DO_SET_MODE,
    "COMPONENT_ARM_DISARM": mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    "NAV_TAKEOFF": mavlink.MAV_CMD_NAV_TAKEOFF,
}


def params(m):
    return [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]


def is_first_rtl(m) -> bool:
    return m.command == mavlink.MAV_CMD_DO_SET_MODE and int(m.param2) == RTL and m.confirmation == 0


@pytest.fixture(scope="module")
def lossy_flight(swarmctl_bin, tmp_path_factory):
    """One agent that loses the first ACK of GUIDED, of arming, of the takeoff and of RTL.

    It climbs slowly (8 m/s to 20 m), so that it is still taking off when the takeoff's ACK
    timeout expires: once it reports its altitude the takeoff needs no retry.
    """
    tmp = tmp_path_factory.mktemp("lossy")
    lossy = {"drop_first_ack": tuple(LAUNCH_COMMANDS.values()), "lose_ack": is_first_rtl, "climb_mps": 8.0}
    swarm = start_swarm(tmp, n_agents=1, agent_options={1: lossy}, decision_period_s=0.3, episode_steps=3)
    try:
        run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp / "run", tmp)
        rc = run.wait(timeout=120)
        yield swarm, run, rc
    finally:
        swarm.stop()


@pytest.mark.parametrize("name", [*LAUNCH_COMMANDS, "end action RTL"])
def test_a_command_whose_first_ack_is_lost_is_resent_with_confirmation_incremented(lossy_flight, name):
    swarm, run, rc = lossy_flight
    if name == "end action RTL":
        sent = [r for r in swarm.agents[0].commands(mavlink.MAV_CMD_DO_SET_MODE) if int(r.msg.param2) == RTL]
    else:
        sent = swarm.agents[0].commands(LAUNCH_COMMANDS[name])
        if name == "DO_SET_MODE":
            sent = [r for r in sent if int(r.msg.param2) != RTL]
    assert len(sent) == 2, f"{name} was sent {[r.msg.confirmation for r in sent]}: expected one retry, then ACKed"
    first, retry = sent
    assert (first.msg.confirmation, retry.msg.confirmation) == (0, 1)
    assert params(retry.msg) == params(first.msg), "the retry is not the same command"
    assert (retry.msg.target_system, retry.msg.target_component) == (1, 1)
    # The retry comes once the ACK timeout has passed, not before (and not much later).
    assert ACK_TIMEOUT_S - 0.1 <= retry.at - first.at <= ACK_TIMEOUT_S + 1.0, retry.at - first.at


def test_after_lost_acks_the_flight_still_completes_and_reports_the_retries(lossy_flight):
    swarm, run, rc = lossy_flight
    assert rc == 0, run.stderr
    report = json.loads((run.run_dir / "report.json").read_text())
    agent = next(v for v in report["vehicles"] if v["sysid"] == 1)
    assert agent["retries"] == 4, agent
    assert agent["final_phase"] == "landed" and agent["end_action_acked"], agent
    assert not swarm.agents[0].armed and swarm.agents[0].on_ground


@pytest.fixture(scope="module")
def stubborn_flight(swarmctl_bin, tmp_path_factory):
    """Agent 1 answers its takeoff IN_PROGRESS and ACCEPTED 2.5 s later (it climbs slowly);
    agent 2 never answers arming; agent 3 is well-behaved."""
    tmp = tmp_path_factory.mktemp("stubborn")
    options = {
        1: {"in_progress": {mavlink.MAV_CMD_NAV_TAKEOFF: 2.5}, "climb_mps": 6.0},
        2: {"ignore": (mavlink.MAV_CMD_COMPONENT_ARM_DISARM,)},
    }
    swarm = start_swarm(tmp, agent_options=options, decision_period_s=0.3, episode_steps=4)
    try:
        run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp / "run", tmp)
        rc = run.wait(timeout=120)
        report_path = run.run_dir / "report.json"
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
        yield swarm, run, rc, report
    finally:
        swarm.stop()


def test_a_command_answered_in_progress_is_not_resent_while_the_vehicle_works_on_it(stubborn_flight):
    swarm, run, rc, report = stubborn_flight
    agent = swarm.agents[0]
    takeoffs = agent.commands(mavlink.MAV_CMD_NAV_TAKEOFF)
    assert [r.msg.confirmation for r in takeoffs] == [0], "the takeoff was resent despite IN_PROGRESS"
    assert agent.received("SET_POSITION_TARGET_GLOBAL_INT"), "the agent never came under swarm control"
    assert next(v for v in report["vehicles"] if v["sysid"] == 1)["retries"] == 0


def test_a_command_never_answered_is_tried_six_times_then_the_vehicle_is_reported(stubborn_flight):
    swarm, run, rc, report = stubborn_flight
    deaf = swarm.agents[1]
    arms = deaf.commands(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    assert [r.msg.confirmation for r in arms] == list(range(RETRIES + 1))
    assert all(params(r.msg) == params(arms[0].msg) for r in arms)
    gaps = [b.at - a.at for a, b in zip(arms, arms[1:])]
    assert all(ACK_TIMEOUT_S - 0.1 <= g <= ACK_TIMEOUT_S + 1.0 for g in gaps), gaps
    # Given up: never sent up, never given a position target.
    assert not deaf.commands(mavlink.MAV_CMD_NAV_TAKEOFF)
    assert not deaf.received("SET_POSITION_TARGET_GLOBAL_INT")
    events = " ".join(next(v for v in report["vehicles"] if v["sysid"] == 2)["events"])
    assert "no COMMAND_ACK after 6 tries" in events and "arming refused" in events, events


def test_the_others_fly_the_mission_without_the_vehicle_that_never_answered(stubborn_flight):
    swarm, run, rc, report = stubborn_flight
    assert rc == 0, run.stderr
    assert report["decisions"] == 4
    for a in (swarm.agents[0], swarm.agents[2]):
        assert a.received("SET_POSITION_TARGET_GLOBAL_INT")
        assert not a.armed and a.on_ground, f"vehicle {a.sysid} was left flying"
    # Every agent got an end action: the mission's RTL for those that flew, LAND (which
    # disarms on the ground) at once for the one that failed to launch.
    for a in (swarm.agents[0], swarm.agents[2]):
        assert [r for r in a.commands(mavlink.MAV_CMD_DO_SET_MODE) if int(r.msg.param2) == RTL]
    assert [r for r in deaf_agent(swarm).commands(mavlink.MAV_CMD_DO_SET_MODE) if int(r.msg.param2) in (RTL, LAND)]


def deaf_agent(swarm):
    return swarm.agents[1]


@pytest.fixture(scope="module")
def rtl_refused(swarmctl_bin, tmp_path_factory):
    """One agent that refuses RTL (as ArduCopter does without a home position), watched for
    4.5 s (three ACK timeouts) from the first end action on; swarmctl is then killed."""
    tmp = tmp_path_factory.mktemp("rtl-refused")
    swarm = start_swarm(tmp, n_agents=1, agent_options={1: {"refuse_modes": (RTL,)}}, decision_period_s=0.3, episode_steps=3)
    run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp / "run", tmp)
    agent = swarm.agents[0]
    try:
        first = agent.wait_for(lambda: [r for r in agent.commands(mavlink.MAV_CMD_DO_SET_MODE) if int(r.msg.param2) == RTL], 60, "the end action")[0]
        deadline = first.at + 3 * ACK_TIMEOUT_S
        while time.monotonic() < deadline and run.proc.poll() is None:
            time.sleep(0.05)
        window = [r for r in agent.commands(mavlink.MAV_CMD_DO_SET_MODE) if first.at <= r.at <= deadline]
        yield agent, window, run.proc.poll()
    finally:
        run.kill()
        swarm.stop()


def test_a_refused_end_action_is_not_resent_faster_than_once_per_ack_timeout(rtl_refused):
    agent, window, rc = rtl_refused
    rtl = [r for r in window if int(r.msg.param2) == RTL]
    assert len(rtl) <= 4, f"{len(rtl)} DO_SET_MODE RTL in {3 * ACK_TIMEOUT_S} s"


def test_an_agent_that_refuses_rtl_is_sent_land_instead_and_brought_down(rtl_refused):
    agent, window, rc = rtl_refused
    assert [r for r in window if int(r.msg.param2) == LAND], "no DO_SET_MODE LAND after RTL was refused"
    assert not agent.armed and agent.on_ground


def test_an_agent_whose_takeoff_is_refused_is_not_left_armed_on_the_ground(swarmctl_bin, tmp_path):
    swarm = start_swarm(
        tmp_path, n_agents=2, agent_options={1: {"deny": (mavlink.MAV_CMD_NAV_TAKEOFF,)}},
        decision_period_s=0.5, episode_steps=12,
    )
    run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp_path / "run", tmp_path)
    refused = swarm.agents[0]
    try:
        takeoff = refused.wait_for(lambda: refused.commands(mavlink.MAV_CMD_NAV_TAKEOFF), 60, "the takeoff")[0]
        time.sleep(max(0.0, takeoff.at + 3.0 - time.monotonic()))
        assert run.proc.poll() is None, "the flight ended early: nothing to compare with"
        assert not refused.armed, "still armed on the ground 3 s after its takeoff was refused"
    finally:
        run.kill()
        swarm.stop()
