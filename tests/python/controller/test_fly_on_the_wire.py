"""A whole `swarmctl fly` flight against three pymavlink-played copters and two targets,
checked frame by frame as the vehicles received it.

The flight is flown once for the module (about ten seconds: 5 decisions 1.2 s apart, long
enough to see the position targets re-sent between decisions) and every test reads its
recording.
"""

from __future__ import annotations

import json
import statistics
from dataclasses import dataclass

import pytest

from conftest import AGENT_ALTITUDES, FRAME, GEOFENCE, Run, Swarm, launch_swarmctl, start_swarm
from fake_vehicle import GUIDED, RTL, mavlink, mavutil

DECISION_PERIOD_S = 1.2
EPISODE_STEPS = 5
POSITION_ONLY = 0x0DF8
RESEND_PERIOD_S = 0.5
# One supervisor tick of swarmctl (50 ms) plus scheduling jitter on a loaded machine.
RESEND_SLACK_S = 0.12


@dataclass
class Flight:
    swarm: Swarm
    run: Run
    rc: int
    report: dict


@pytest.fixture(scope="module")
def flight(swarmctl_bin, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flight")
    swarm = start_swarm(tmp, decision_period_s=DECISION_PERIOD_S, episode_steps=EPISODE_STEPS)
    try:
        run = launch_swarmctl(swarmctl_bin, swarm.mission, tmp / "run", tmp)
        rc = run.wait(timeout=120)
        report_path = run.run_dir / "report.json"
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
        yield Flight(swarm, run, rc, report)
    finally:
        swarm.stop()


def test_the_flight_completes_with_exit_0_and_every_agent_landed(flight):
    assert flight.rc == 0, flight.run.stderr
    assert flight.report["end_reason"] == "episode complete"
    assert flight.report["decisions"] == EPISODE_STEPS
    agents = [v for v in flight.report["vehicles"] if v["role"].startswith("agent")]
    assert len(agents) == 3
    assert all(v["final_phase"] == "landed" and v["end_action_acked"] for v in agents), agents
    for a in flight.swarm.agents:
        assert not a.armed and a.on_ground and a.mode == RTL, f"vehicle {a.sysid} was left flying"


def test_gcs_heartbeats_reach_every_vehicle_at_1_hz_as_sysid_255_compid_190(flight):
    for v in flight.swarm.vehicles:
        hbs = [r for r in v.received("HEARTBEAT")]
        assert hbs, f"vehicle {v.sysid} heard no heartbeat"
        assert all((r.src_system, r.src_component) == (255, 190) for r in hbs)
        assert all(r.msg.type == mavlink.MAV_TYPE_GCS for r in hbs)
        gaps = [b.at - a.at for a, b in zip(hbs, hbs[1:])]
        assert len(gaps) >= 5, f"vehicle {v.sysid}: only {len(hbs)} heartbeats"
        assert 0.9 <= statistics.median(gaps) <= 1.1, gaps
        assert max(gaps) < 1.5, gaps


def test_each_agent_is_set_to_guided_then_armed_then_sent_to_its_mission_altitude(flight):
    for a, alt in zip(flight.swarm.agents, AGENT_ALTITUDES):
        cmds = [r.msg for r in a.commands() if r.msg.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
        assert all(c.target_system == a.sysid and c.target_component == 1 for c in cmds)
        kinds = [c.command for c in cmds]
        guided = kinds.index(mavlink.MAV_CMD_DO_SET_MODE)
        arm = kinds.index(mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        takeoff = kinds.index(mavlink.MAV_CMD_NAV_TAKEOFF)
        assert guided < arm < takeoff, kinds
        assert (cmds[guided].param1, cmds[guided].param2) == (1, GUIDED)
        assert cmds[arm].param1 == 1
        assert cmds[takeoff].param7 == pytest.approx(alt)
        # Nothing was lost on this flight: every command went once.
        assert all(c.confirmation == 0 for c in cmds), [(c.command, c.confirmation) for c in cmds]


def test_targets_are_only_listened_to_never_commanded(flight):
    for t in flight.swarm.targets:
        assert not t.received("SET_POSITION_TARGET_GLOBAL_INT")
        flying = {mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF}
        assert not [r for r in t.commands() if r.msg.command in flying]


def position_targets(vehicle):
    return [r for r in vehicle.received("SET_POSITION_TARGET_GLOBAL_INT")]


def test_position_targets_are_position_only_in_the_relative_alt_frame_inside_the_geofence(flight):
    lo, hi = GEOFENCE["min"], GEOFENCE["max"]
    eps = 1e-4  # 1e-7 degree quantization is about a centimetre: far below this
    on_fence = 0
    for a, alt in zip(flight.swarm.agents, AGENT_ALTITUDES):
        targets = position_targets(a)
        assert len(targets) >= EPISODE_STEPS, f"vehicle {a.sysid}: {len(targets)} position targets"
        takeoff = a.commands(mavlink.MAV_CMD_NAV_TAKEOFF)[0].at
        assert targets[0].at > takeoff, "a position target was sent before the takeoff"
        for r in targets:
            m = r.msg
            assert (m.target_system, m.target_component) == (a.sysid, 1)
            assert m.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT == 6
            assert m.type_mask == POSITION_ONLY
            assert m.alt == pytest.approx(alt)
            assert GEOFENCE["min_altitude_m"] <= m.alt <= GEOFENCE["max_altitude_m"]
            x, y = FRAME.geo_to_map(m.lat_int * 1e-7, m.lon_int * 1e-7)
            assert lo[0] - eps <= x <= hi[0] + eps and lo[1] - eps <= y <= hi[1] + eps, (a.sysid, x, y)
            on_fence += min(abs(x - lo[0]), abs(x - hi[0]), abs(y - lo[1]), abs(y - hi[1])) < eps
    # The targets stand outside the fence: the policy pushed against it and was clamped.
    assert on_fence > 0, "no waypoint reached the geofence: the clamp was never exercised"
    # The swarm moved: the heuristic does not hold every agent for a whole episode.
    assert any(len({(r.msg.lat_int, r.msg.lon_int) for r in position_targets(a)}) > 1 for a in flight.swarm.agents)


def swarm_position_targets(a):
    """The agent's position targets until its end action, and the gaps between them as sent
    (swarmctl's own time_boot_ms: its send rate, free of our receive jitter), in seconds."""
    end = a.commands(mavlink.MAV_CMD_DO_SET_MODE)[-1].at
    targets = [r for r in position_targets(a) if r.at < end]
    sent_ms = [r.msg.time_boot_ms for r in targets]
    return targets, [(b - a_) / 1000 for a_, b in zip(sent_ms, sent_ms[1:])]


def test_position_targets_are_resent_between_decisions_at_about_2_hz(flight):
    for a in flight.swarm.agents:
        targets, gaps = swarm_position_targets(a)
        assert gaps, f"vehicle {a.sysid}: fewer than two position targets"
        # The 500 ms bound itself is held on the paused clock, where no loaded machine delays
        # a tick (tests/flight_clock.rs, position_targets_are_never_more_than_500_ms_apart_...);
        # here, in real time, with the slack of a loaded machine.
        assert max(gaps) <= RESEND_PERIOD_S + RESEND_SLACK_S, gaps
        # Between two decisions 1.2 s apart there are at least two re-sends of the same point.
        resent = sum(1 for p, q in zip(targets, targets[1:]) if (p.msg.lat_int, p.msg.lon_int) == (q.msg.lat_int, q.msg.lon_int))
        assert resent >= 2 * (EPISODE_STEPS - 1), (a.sysid, resent)
        # Decisions and re-sends together: more than 2 per second.
        assert len(gaps) / sum(gaps) >= 2.0, gaps


def test_the_end_action_rtl_goes_to_every_agent_and_position_targets_stop(flight):
    for a in flight.swarm.agents:
        modes = a.commands(mavlink.MAV_CMD_DO_SET_MODE)
        end = modes[-1]
        assert (end.msg.param1, end.msg.param2) == (1, RTL)
        assert not [r for r in position_targets(a) if r.at > end.at + 0.05], "position targets after the end action"


def test_the_run_directory_holds_a_tlog_pymavlink_reads_and_the_report(flight):
    tlogs = list(flight.run.run_dir.glob("*.tlog"))
    assert len(tlogs) == 1, list(flight.run.run_dir.iterdir())
    log = mavutil.mavlink_connection(str(tlogs[0]), dialect="ardupilotmega")
    seen: dict[tuple[int, int], int] = {}
    types: set[str] = set()
    timestamps = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() == "BAD_DATA":
            continue
        types.add(m.get_type())
        timestamps.append(m._timestamp)
        if m.get_type() == "HEARTBEAT":
            key = (m.get_srcSystem(), m.get_srcComponent())
            seen[key] = seen.get(key, 0) + 1
    log.close()
    # Both directions are logged: the GCS's heartbeats and every vehicle's.
    assert seen.get((255, 190), 0) >= 5, seen
    for v in flight.swarm.vehicles:
        assert seen.get((v.sysid, 1), 0) >= 5, (v.sysid, seen)
    assert {"COMMAND_LONG", "COMMAND_ACK", "SET_POSITION_TARGET_GLOBAL_INT", "GLOBAL_POSITION_INT"} <= types
    # Timestamps are wall-clock microseconds, in order.
    assert timestamps == sorted(timestamps)
    assert all(1.6e9 < t < 4e9 for t in timestamps[:10])

    report = json.loads((flight.run.run_dir / "report.json").read_text())
    assert report["frames_logged"] > 0
    assert {v["sysid"] for v in report["vehicles"]} == {1, 2, 3, 101, 102}
