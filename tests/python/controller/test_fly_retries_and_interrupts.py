"""Commands whose COMMAND_ACK is lost are sent again; Ctrl-C brings every agent home."""

from __future__ import annotations

import json
import time

import pytest

from conftest import launch_swarmctl, start_swarm
from fake_vehicle import RTL, mavlink

ACK_TIMEOUT_S = 1.5
LAUNCH_COMMANDS = {
    "DO_SET_MODE": mavlink.MAV_CMD_DO_SET_MODE,
    "COMPONENT_ARM_DISARM": mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
    "NAV_TAKEOFF": mavlink.MAV_CMD_NAV_TAKEOFF,
}


@pytest.fixture(scope="module")
def lossy_flight(swarmctl_bin, tmp_path_factory):
    """One agent that loses the first ACK of GUIDED, of arming and of the takeoff.

    It climbs slowly (8 m/s to 20 m), so that it is still taking off when the takeoff's ACK
    timeout expires: once it reports its altitude the takeoff needs no retry.
    """
    tmp = tmp_path_factory.mktemp("lossy")
    lossy = {"drop_first_ack": tuple(LAUNCH_COMMANDS.values()), "climb_mps": 8.0}
    swarm = start_swarm(
        tmp, n_agents=1, agent_options={1: lossy},
        decision_period_s=0.3, episode_steps=3,
    )
    try:
        run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp / "run", tmp)
        rc = run.wait(timeout=120)
        yield swarm, run, rc
    finally:
        swarm.stop()


@pytest.mark.parametrize("name", list(LAUNCH_COMMANDS))
def test_a_command_whose_first_ack_is_lost_is_resent_with_confirmation_incremented(lossy_flight, name):
    swarm, run, rc = lossy_flight
    command = LAUNCH_COMMANDS[name]
    sent = swarm.agents[0].commands(command)
    assert len(sent) >= 2, f"{name} was sent {len(sent)} time(s): no retry after the lost ACK"
    first, retry = sent[0], sent[1]
    assert first.msg.confirmation == 0
    assert retry.msg.confirmation == 1
    params = lambda m: [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]  # noqa: E731
    assert params(retry.msg) == params(first.msg), "the retry is not the same command"
    # The retry comes after the ACK timeout, not before (and not much later).
    assert ACK_TIMEOUT_S - 0.1 <= retry.at - first.at <= ACK_TIMEOUT_S + 1.0, retry.at - first.at
    # The retry was ACKed: the launch went on.
    if name != "DO_SET_MODE":
        assert len(sent) == 2, [r.msg.confirmation for r in sent]


def test_after_lost_acks_the_flight_still_completes_and_reports_the_retries(lossy_flight):
    swarm, run, rc = lossy_flight
    assert rc == 0, run.stderr
    report = json.loads((run.run_dir / "report.json").read_text())
    agent = next(v for v in report["vehicles"] if v["sysid"] == 1)
    assert agent["retries"] == 3, agent
    assert agent["final_phase"] == "landed"


def test_sigint_mid_flight_sends_rtl_to_every_agent_then_exits_130(swarmctl_bin, tmp_path):
    swarm = start_swarm(tmp_path, decision_period_s=0.3, episode_steps=1000)
    run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp_path / "run", tmp_path)
    try:
        for a in swarm.agents:
            a.wait_for(lambda a=a: len(a.received("SET_POSITION_TARGET_GLOBAL_INT")) >= 3, 60, "swarm control")
        assert run.proc.poll() is None, run.stderr
        signalled = time.monotonic()
        run.interrupt()
        rc = run.wait(timeout=60)
        assert rc == 130, run.stderr
        for a in swarm.agents:
            ends = [r for r in a.commands(mavlink.MAV_CMD_DO_SET_MODE) if r.at >= signalled]
            assert ends, f"vehicle {a.sysid} got no end action after SIGINT"
            assert ends[0].msg.param1 == 1 and ends[0].msg.param2 == RTL
            assert not a.armed and a.on_ground, f"vehicle {a.sysid} was left flying"
        report = json.loads((run.run_dir / "report.json").read_text())
        assert report["interrupted"] is True and report["end_reason"] == "interrupted"
        assert all(v["end_action_acked"] for v in report["vehicles"] if v["role"].startswith("agent"))
    finally:
        run.kill()
        swarm.stop()
