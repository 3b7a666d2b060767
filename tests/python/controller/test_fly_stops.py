"""However a flight stops (Ctrl-C, SIGTERM, --max-duration), every agent gets the end
action and is brought down; a vehicle that goes silent leaves the swarm and rejoins it."""

from __future__ import annotations

import json
import signal
import time

import pytest

from conftest import launch_swarmctl, start_swarm
from fake_vehicle import LAND, RTL, mavlink


def end_actions(vehicle, after: float):
    return [r for r in vehicle.commands(mavlink.MAV_CMD_DO_SET_MODE) if r.at >= after]


def wait_for_swarm_control(swarm, run, timeout=60.0):
    for a in swarm.agents:
        a.wait_for(lambda a=a: len(a.received("SET_POSITION_TARGET_GLOBAL_INT")) >= 3, timeout, "swarm control")
    assert run.proc.poll() is None, run.stderr


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_mid_flight_sends_rtl_to_every_agent_then_exits_130(swarmctl_bin, tmp_path, signum):
    swarm = start_swarm(tmp_path, decision_period_s=0.3, episode_steps=1000)
    run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp_path / "run", tmp_path)
    try:
        wait_for_swarm_control(swarm, run)
        signalled = time.monotonic()
        run.proc.send_signal(signum)
        rc = run.wait(timeout=60)
        assert rc == 130, run.stderr
        for a in swarm.agents:
            ends = end_actions(a, signalled)
            assert ends, f"vehicle {a.sysid} got no end action after the signal"
            assert (ends[0].msg.param1, ends[0].msg.param2) == (1, RTL)
            assert not a.armed and a.on_ground, f"vehicle {a.sysid} was left flying"
        report = json.loads((run.run_dir / "report.json").read_text())
        assert report["interrupted"] is True and report["end_reason"] == "interrupted"
        assert all(v["end_action_acked"] for v in report["vehicles"] if v["role"].startswith("agent"))
    finally:
        run.kill()
        swarm.stop()


def test_max_duration_ends_the_flight_with_the_missions_end_action_land(swarmctl_bin, tmp_path):
    swarm = start_swarm(tmp_path, decision_period_s=0.3, episode_steps=1000, end_action="land")
    run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp_path / "run", tmp_path, "--max-duration", "5")
    try:
        rc = run.wait(timeout=60)
        assert rc == 0, run.stderr
        for a in swarm.agents:
            modes = a.commands(mavlink.MAV_CMD_DO_SET_MODE)
            assert (modes[-1].msg.param1, modes[-1].msg.param2) == (1, LAND)
            assert not [r for r in modes if int(r.msg.param2) == RTL]
            assert not a.armed and a.on_ground
        report = json.loads((run.run_dir / "report.json").read_text())
        assert report["end_reason"] == "max duration reached"
        assert 0 < report["decisions"] < 1000
    finally:
        run.kill()
        swarm.stop()


def test_a_vehicle_silent_past_the_timeout_is_dropped_and_rejoins_when_heard_again(swarmctl_bin, tmp_path):
    swarm = start_swarm(tmp_path, decision_period_s=0.3, episode_steps=45)
    run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp_path / "run", tmp_path)
    quiet = swarm.agents[1]
    try:
        wait_for_swarm_control(swarm, run)
        muted = time.monotonic()
        quiet.mute(5.0)
        rc = run.wait(timeout=90)
        assert rc == 0, run.stderr
        targets = [r.at - muted for r in quiet.received("SET_POSITION_TARGET_GLOBAL_INT")]
        # Lost after 3 s of silence: no position target while it is out of the swarm...
        assert not [t for t in targets if 3.3 <= t <= 5.0], targets
        # ...and the swarm takes it back once heard again.
        assert [t for t in targets if t > 5.5], "no position target after the vehicle was heard again"
        report = json.loads((run.run_dir / "report.json").read_text())
        events = " ".join(next(v for v in report["vehicles"] if v["sysid"] == quiet.sysid)["events"])
        assert "lost" in events and "rejoins" in events, events
        assert all(not a.armed and a.on_ground for a in swarm.agents)
    finally:
        run.kill()
        swarm.stop()
