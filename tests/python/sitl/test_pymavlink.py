"""pymavlink as the ground station: the behaviour issue 3 asks of the bundled SITL."""
import math
import socket
import time

from pymavlink import mavutil

mav = mavutil.mavlink
GUIDED = 4
TIMEOUT_S = 30


def wait(m, msg_type, cond=lambda msg: True, timeout=TIMEOUT_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = m.recv_match(type=msg_type, blocking=True, timeout=1)
        if msg is not None and cond(msg):
            return msg
    raise AssertionError(f"no matching {msg_type} within {timeout} s")


def ack(m, command, timeout=10):
    return wait(m, "COMMAND_ACK", lambda a: a.command == command, timeout).result


def command(m, cmd, *params):
    p = list(params) + [0] * (7 - len(params))
    m.mav.command_long_send(m.target_system, m.target_component, cmd, 0, *p)
    return ack(m, cmd)


def wait_gps(m):
    wait(m, "GPS_RAW_INT", lambda g: g.fix_type >= 3)
    wait(m, "EKF_STATUS_REPORT", lambda e: e.flags & mav.EKF_POS_HORIZ_ABS)


def guided_takeoff(m, alt):
    wait_gps(m)
    assert command(m, mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED) == mav.MAV_RESULT_ACCEPTED
    wait(m, "HEARTBEAT", lambda h: h.custom_mode == GUIDED)
    m.arducopter_arm()
    assert ack(m, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_ACCEPTED
    m.motors_armed_wait()
    assert command(m, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == mav.MAV_RESULT_ACCEPTED
    wait(m, "GLOBAL_POSITION_INT", lambda g: g.relative_alt > (alt - 0.5) * 1000)


def test_every_vehicle_sends_heartbeats_with_its_own_sysid_and_type(sitl):
    types = []
    for i, v in enumerate(sitl.vehicles):
        m = sitl.connect(i)
        hb = wait(m, "HEARTBEAT", lambda h: h.get_srcSystem() == v["sysid"])
        assert hb.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        types.append(hb.type)
        m.close()
    assert types == [mav.MAV_TYPE_QUADROTOR] * 3 + [mav.MAV_TYPE_GROUND_ROVER] * 2


def test_guided_arm_takeoff_and_fly_to_a_position_target(sitl):
    m = sitl.connect(0)
    guided_takeoff(m, 10)
    here = wait(m, "GLOBAL_POSITION_INT")
    lat = here.lat + int(40 / 111320 * 1e7)
    m.mav.set_position_target_global_int_send(
        0, m.target_system, m.target_component, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        0b0000111111111000, lat, here.lon, 15, 0, 0, 0, 0, 0, 0, 0, 0)

    def arrived(g):
        dn = (g.lat - lat) / 1e7 * 111320
        de = (g.lon - here.lon) / 1e7 * 111320 * math.cos(math.radians(g.lat / 1e7))
        return math.hypot(dn, de) < 1.5 and abs(g.relative_alt - 15000) < 700

    wait(m, "GLOBAL_POSITION_INT", arrived, timeout=60)
    assert m.flightmode == "GUIDED"


def test_a_local_ned_velocity_target_moves_the_vehicle(sitl):
    m = sitl.connect(1)
    wait_gps(m)
    m.set_mode("GUIDED")  # pymavlink's own mode switch
    wait(m, "HEARTBEAT", lambda h: h.custom_mode == GUIDED)
    guided_takeoff(m, 5)
    m.mav.set_position_target_local_ned_send(
        0, m.target_system, m.target_component, mav.MAV_FRAME_LOCAL_NED,
        0b0000111111000111, 0, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0)
    wait(m, "LOCAL_POSITION_NED", lambda p: abs(p.vy - 2.0) < 0.1)


def test_refusals_carry_arducopters_results(sitl_factory):
    s = sitl_factory("--vehicles", "1", "--gps-lock", "3600")
    m = s.connect(0)
    # Before GPS lock: arming and GUIDED fail.
    assert command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_FAILED
    assert command(m, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_FAILED
    # Unknown commands are unsupported.
    assert command(m, mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    m.close()

    s = sitl_factory("--vehicles", "1", "--gps-lock", "0", "--ekf-ready", "0")
    m = s.connect(0)
    wait_gps(m)
    # Takeoff while disarmed (in GUIDED), and armed outside GUIDED.
    assert command(m, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_ACCEPTED
    assert command(m, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == mav.MAV_RESULT_FAILED
    assert command(m, mav.MAV_CMD_DO_SET_MODE, 1, 0) == mav.MAV_RESULT_ACCEPTED  # STABILIZE
    assert command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    assert command(m, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == mav.MAV_RESULT_FAILED
    assert command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
    # Arming in LAND.
    assert command(m, mav.MAV_CMD_DO_SET_MODE, 1, 9) == mav.MAV_RESULT_ACCEPTED
    assert command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_FAILED


def test_arming_is_refused_until_the_ekf_uses_the_gps_then_accepted(sitl_factory):
    # ArduCopter's EKF needs about 40 s after boot; 20 s here (simulated, at 5x real time).
    s = sitl_factory("--vehicles", "1", "--gps-lock", "1", "--ekf-ready", "20", "--speedup", "5")
    m = s.connect(0)
    m.mav.command_long_send(m.target_system, m.target_component, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    text = wait(m, "STATUSTEXT", lambda t: t.text.startswith("Arm: "))
    assert text.severity == mav.MAV_SEVERITY_CRITICAL, text
    assert ack(m, mav.MAV_CMD_COMPONENT_ARM_DISARM) == mav.MAV_RESULT_FAILED
    prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
    st = wait(m, "SYS_STATUS")
    assert st.onboard_control_sensors_present & prearm and not st.onboard_control_sensors_health & prearm
    wait(m, "STATUSTEXT", lambda t: t.text == "EKF3 IMU0 is using GPS")
    wait(m, "SYS_STATUS", lambda st: st.onboard_control_sensors_health & prearm)
    assert command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    m.motors_armed_wait()


def test_get_and_set_a_parameter(sitl):
    m = sitl.connect(0)
    m.mav.param_request_read_send(m.target_system, m.target_component, b"WPNAV_SPEED", -1)
    p = wait(m, "PARAM_VALUE", lambda p: p.param_id == "WPNAV_SPEED")
    assert p.param_value == 500
    m.param_set_send("WPNAV_SPEED", 800)
    p = wait(m, "PARAM_VALUE", lambda p: p.param_id == "WPNAV_SPEED")
    assert p.param_value == 800
    m.mav.param_request_read_send(m.target_system, m.target_component, b"SYSID_THISMAV", -1)
    assert wait(m, "PARAM_VALUE", lambda p: p.param_id == "SYSID_THISMAV").param_value == 1


def test_the_gcs_failsafe_switches_to_rtl_when_heartbeats_stop(sitl):
    m = sitl.connect(2)
    m.param_set_send("FS_GCS_ENABLE", 1)
    wait(m, "PARAM_VALUE", lambda p: p.param_id == "FS_GCS_ENABLE" and p.param_value == 1)
    m.param_set_send("FS_GCS_TIMEOUT", 2)
    wait(m, "PARAM_VALUE", lambda p: p.param_id == "FS_GCS_TIMEOUT" and p.param_value == 2)
    # Heartbeats while arming and taking off; the sim runs 5x real time, so send often.
    m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    wait_gps(m)
    m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert command(m, mav.MAV_CMD_DO_SET_MODE, 1, GUIDED) == mav.MAV_RESULT_ACCEPTED
    m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert command(m, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == mav.MAV_RESULT_ACCEPTED
    # Now silence: RTL within FS_GCS_TIMEOUT (2 s simulated).
    # ArduCopter says "GCS Failsafe" and switches to RTL (FS_GCS_ENABLE 1).
    wait(m, "STATUSTEXT", lambda t: t.text.startswith("GCS Failsafe"))
    wait(m, "HEARTBEAT", lambda h: h.custom_mode == 6)


def test_udp_per_vehicle_port_answers_the_peer_that_writes(sitl):
    m = sitl.connect(1, transport="udp")
    hb = wait(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 2)
    assert hb.type == mav.MAV_TYPE_QUADROTOR
    m.mav.param_request_read_send(2, 1, b"MAV_SYSID", -1)
    assert wait(m, "PARAM_VALUE", lambda p: p.param_id == "MAV_SYSID").param_value == 2


def test_all_vehicles_send_to_one_gcs_address_with_out(sitl_factory):
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    port = gcs.port.getsockname()[1]
    sitl_factory("--vehicles", "3", "--no-tcp", "--out", f"udp:127.0.0.1:{port}")
    seen = set()
    deadline = time.monotonic() + TIMEOUT_S
    while len(seen) < 3 and time.monotonic() < deadline:
        hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=1)
        if hb is not None:
            seen.add(hb.get_srcSystem())
    assert seen == {1, 2, 3}


def test_a_vehicle_failed_from_the_command_line_goes_silent(sitl_factory):
    s = sitl_factory("--vehicles", "2", "--fail", "1@2:silent", "--speedup", "5")
    m = s.connect(0)
    # Heartbeats until 2 s simulated, then nothing.
    deadline = time.monotonic() + 10
    last = time.monotonic()
    while time.monotonic() < deadline:
        if m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is not None:
            last = time.monotonic()
        elif time.monotonic() - last > 2:
            break
    assert time.monotonic() - last > 2, "vehicle 1 kept sending"
    assert s.connect(1) is not None  # vehicle 2 is fine


def test_faults_from_a_yaml_file_cut_a_link(sitl_factory, tmp_path):
    f = tmp_path / "faults.yaml"
    f.write_text("faults:\n  cuts:\n    - {vehicles: [1], at_s: 0, restore_s: 3}\n")
    s = sitl_factory("--vehicles", "1", "--faults", str(f))
    m = mavutil.mavlink_connection("tcp:" + s.vehicles[0]["tcp"], source_system=255)
    t0 = time.monotonic()
    assert m.wait_heartbeat(timeout=10) is not None
    assert time.monotonic() - t0 > 2, "the cut link carried a heartbeat"


def test_a_mission_file_places_its_sim_vehicles_with_their_sysids(sitl_factory):
    import pathlib
    mission = pathlib.Path(__file__).resolve().parents[3] / "missions" / "paper-3-agents.yaml"
    s = sitl_factory("--mission", str(mission))
    assert [v["sysid"] for v in s.vehicles] == [1, 2, 3, 101, 102]
    assert [v["kind"] for v in s.vehicles] == ["copter"] * 3 + ["target"] * 2
    m = s.connect(3)
    assert wait(m, "HEARTBEAT", lambda h: h.get_srcSystem() == 101).type == mav.MAV_TYPE_GROUND_ROVER


def test_with_a_signing_key_the_vehicle_signs_and_obeys_only_signed_commands(sitl_factory, tmp_path):
    # pymavlink is the reference implementation of MAVLink 2 signing here: it checks every
    # signature the SITL makes, and the SITL must accept pymavlink's.
    key = bytes(range(32))
    key_file = tmp_path / "swarm.key"
    key_file.write_text(key.hex())
    s = sitl_factory("--vehicles", "1", "--gps-lock", "0", "--ekf-ready", "0", "--speedup", "5", "--signing-key", str(key_file))

    plain = s.connect(0)
    plain.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_SERVO, 0, 1, 1500, 0, 0, 0, 0, 0)
    assert plain.recv_match(type="COMMAND_ACK", blocking=True, timeout=3) is None, "an unsigned command was answered"
    plain.close()

    signed = s.connect(0)
    signed.setup_signing(key, sign_outgoing=True)
    assert command(signed, mav.MAV_CMD_DO_SET_SERVO, 1, 1500) == mav.MAV_RESULT_UNSUPPORTED
    hb = wait(signed, "HEARTBEAT")
    assert hb._signed, "the vehicle's heartbeat is not signed"
    assert signed.mav.signing.badsig_count == 0 and signed.mav.signing.unsigned_count == 0

    wrong = s.connect(0)
    wrong.setup_signing(bytes(32 * [7]), sign_outgoing=True, allow_unsigned_callback=lambda mav, msgid: True)
    wrong.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_SERVO, 0, 1, 1500, 0, 0, 0, 0, 0)
    assert wrong.recv_match(type="COMMAND_ACK", blocking=True, timeout=3) is None, "a command signed with another key was answered"
