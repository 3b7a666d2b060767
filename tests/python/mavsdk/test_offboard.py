"""MAVSDK, PX4's own SDK, flies `swarm-sitl --autopilot px4` through its own API: connect,
health, arm, takeoff, OFFBOARD position setpoints, stop, land. What MAVSDK reports (position,
flight mode, armed, in air, version, parameters, status texts) is checked at each step. If
MAVSDK cannot fly it, the PX4 personality is wrong (sitl/README.md, "The PX4 personality")."""
import asyncio
import math

from conftest import bounded, connect, stop_server

from mavsdk.action import ActionError
from mavsdk.offboard import OffboardError, PositionNedYaw
from mavsdk.telemetry import FlightMode


def run(coro, timeout=240):
    return asyncio.run(asyncio.wait_for(coro, timeout))


def test_mavsdk_flies_the_px4_personality_with_offboard_position_setpoints(sitl_factory):
    sitl = sitl_factory("--gps-lock", "1", "--ekf-ready", "3")
    assert sitl.vehicles[0]["autopilot"] == "px4"

    async def flight():
        drone = await connect(sitl)
        try:
            version = await asyncio.wait_for(drone.info.get_version(), 20)
            assert (version.flight_sw_major, version.flight_sw_minor) == (1, 15)
            await bounded(
                drone.telemetry.health(),
                lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable,
                30,
                "health: global position, home, armable",
            )
            home = await bounded(drone.telemetry.home(), lambda h: True, 10, "the home position")
            assert await bounded(drone.telemetry.armed(), lambda a: True, 10, "armed state") is False
            assert await bounded(drone.telemetry.in_air(), lambda a: True, 10, "in-air state") is False

            await drone.action.set_takeoff_altitude(10.0)
            await drone.action.arm()
            await bounded(drone.telemetry.armed(), lambda a: a, 10, "armed")
            await drone.action.takeoff()
            await bounded(drone.telemetry.in_air(), lambda a: a, 20, "in air")
            up = await bounded(drone.telemetry.position(), lambda p: p.relative_altitude_m > 9.5, 40, "10 m up")
            assert abs(up.absolute_altitude_m - home.absolute_altitude_m - up.relative_altitude_m) < 0.5
            # PX4 holds (AUTO.LOITER) when its takeoff is done.
            await bounded(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 20, "HOLD after takeoff")

            # MAVSDK wants a setpoint before offboard.start(), and PX4 wants the stream.
            await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -10.0, 0.0))
            await drone.offboard.start()
            await bounded(drone.telemetry.flight_mode(), lambda m: m == FlightMode.OFFBOARD, 10, "OFFBOARD")
            await drone.offboard.set_position_ned(PositionNedYaw(20.0, 10.0, -12.0, 90.0))

            def there(pv):
                p = pv.position
                return math.dist((p.north_m, p.east_m, p.down_m), (20.0, 10.0, -12.0)) < 0.5

            await bounded(drone.telemetry.position_velocity_ned(), there, 40, "the offboard setpoint (20, 10, -12) NED")
            pos = await bounded(drone.telemetry.position(), lambda p: True, 10, "a position")
            north = (pos.latitude_deg - home.latitude_deg) * math.pi / 180 * 6378137.0
            east = (pos.longitude_deg - home.longitude_deg) * math.pi / 180 * 6378137.0 * math.cos(math.radians(home.latitude_deg))
            assert abs(north - 20.0) < 1.0 and abs(east - 10.0) < 1.0, (north, east)
            assert abs(pos.relative_altitude_m - 12.0) < 0.5
            assert await bounded(drone.telemetry.flight_mode(), lambda m: True, 10, "flight mode") == FlightMode.OFFBOARD

            await drone.offboard.stop()
            await bounded(drone.telemetry.flight_mode(), lambda m: m == FlightMode.HOLD, 10, "HOLD after offboard.stop()")
            await drone.action.land()
            await bounded(drone.telemetry.flight_mode(), lambda m: m == FlightMode.LAND, 10, "LAND")
            await bounded(drone.telemetry.in_air(), lambda a: not a, 60, "on the ground")
            # PX4 disarms itself COM_DISARM_LAND (2 s) after landing.
            await bounded(drone.telemetry.armed(), lambda a: not a, 20, "disarmed after landing")
            down = await bounded(drone.telemetry.position(), lambda p: True, 10, "a position")
            assert abs(down.relative_altitude_m) < 0.3
        finally:
            stop_server(drone)

    run(flight())


def test_mavsdk_reads_and_sets_px4s_parameters(sitl_factory):
    sitl = sitl_factory("--gps-lock", "1", "--ekf-ready", "3")

    async def params():
        drone = await connect(sitl)
        try:
            assert abs(await asyncio.wait_for(drone.param.get_param_float("COM_OF_LOSS_T"), 20) - 1.0) < 1e-6
            assert await asyncio.wait_for(drone.param.get_param_int("NAV_DLL_ACT"), 20) == 0
            assert await asyncio.wait_for(drone.param.get_param_int("COM_OBL_RC_ACT"), 20) == 0
            assert await asyncio.wait_for(drone.param.get_param_int("COM_RCL_EXCEPT"), 20) == 0
            assert await asyncio.wait_for(drone.param.get_param_int("MAV_SYS_ID"), 20) == 1
            await asyncio.wait_for(drone.param.set_param_int("COM_OBL_RC_ACT", 4), 20)
            assert await asyncio.wait_for(drone.param.get_param_int("COM_OBL_RC_ACT"), 20) == 4
            await asyncio.wait_for(drone.param.set_param_float("COM_OF_LOSS_T", 2.5), 20)
            assert abs(await asyncio.wait_for(drone.param.get_param_float("COM_OF_LOSS_T"), 20) - 2.5) < 1e-6
        finally:
            stop_server(drone)

    run(params())


def test_mavsdk_sees_px4s_arming_refusal_while_the_estimator_warms_up(sitl_factory):
    # 40 simulated s of estimator warm-up (a cold PX4 said "Preflight Fail: ..." for ~35 s).
    sitl = sitl_factory("--gps-lock", "1", "--ekf-ready", "40")

    async def refused():
        drone = await connect(sitl)
        try:
            texts = []

            async def collect():
                async for t in drone.telemetry.status_text():
                    texts.append(t.text)

            collector = asyncio.ensure_future(collect())
            health = await bounded(drone.telemetry.health(), lambda h: True, 10, "health")
            assert not health.is_armable
            try:
                await asyncio.wait_for(drone.action.arm(), 20)
                raise AssertionError("PX4 armed before its estimator was ready")
            except ActionError as e:
                assert "DENIED" in str(e._result.result) or "REJECTED" in str(e._result.result), e
            await asyncio.sleep(1.0)
            collector.cancel()
            assert any(t.startswith("Preflight Fail:") for t in texts), texts
            # Offboard cannot start without a setpoint (MAVSDK checks first).
            try:
                await asyncio.wait_for(drone.offboard.start(), 10)
                raise AssertionError("offboard started without a setpoint")
            except OffboardError:
                pass
        finally:
            stop_server(drone)

    run(refused())
