"""Vehicles played with pymavlink, for checking `swarmctl fly` on the wire.

A `FakeVehicle` is one MAVLink system on its own loopback UDP port (pymavlink `udpin`
on port 0, so the OS picks a free port; swarmctl reaches it as `udpout:127.0.0.1:PORT`).
It answers the way ArduCopter does as far as swarmctl is concerned: HEARTBEAT with the
ArduCopter mode in `custom_mode` and the armed flag, GPS_RAW_INT with a 3D fix,
GLOBAL_POSITION_INT, EXTENDED_SYS_STATE, COMMAND_ACK for every COMMAND_LONG, GUIDED /
RTL / LAND mode changes, arming, takeoff, flight towards the last position target, and
an automatic disarm once RTL or LAND has brought it to the ground. A target plays a ground
radio: it only reports its position. Every frame received is recorded with the time it
arrived, for the tests to inspect.

What lives here: the vehicle model and the WGS84 <-> local map conversion it needs (the
same ECEF / east-north-up tangent plane as `crates/mission/src/frame.rs`). What does not:
missions and the swarmctl process (see `conftest.py`).
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from dataclasses import dataclass

# pymavlink chooses its wire protocol when imported: swarmctl speaks MAVLink 2.
os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink

# ArduCopter flight modes (HEARTBEAT.custom_mode).
STABILIZE, GUIDED, LOITER, RTL, LAND = 0, 4, 5, 6, 9

WGS84_A = 6_378_137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def _ecef(lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    la, lo = math.radians(lat), math.radians(lon)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(la) ** 2)
    return (
        (n + alt) * math.cos(la) * math.cos(lo),
        (n + alt) * math.cos(la) * math.sin(lo),
        (n * (1.0 - WGS84_E2) + alt) * math.sin(la),
    )


def _geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    lon = math.atan2(y, x)
    r = math.hypot(x, y)
    lat = math.atan2(z, r * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(5):
        n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        alt = r / math.cos(lat) - n
        lat = math.atan2(z, r * (1.0 - WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt


@dataclass(frozen=True)
class MapFrame:
    """The mission's map on Earth: origin (south-west corner, WGS84) and size in metres."""

    lat: float
    lon: float
    alt: float
    size_e: float
    size_n: float

    def _axes(self):
        la, lo = math.radians(self.lat), math.radians(self.lon)
        east = (-math.sin(lo), math.cos(lo), 0.0)
        north = (-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la))
        up = (math.cos(la) * math.cos(lo), math.cos(la) * math.sin(lo), math.sin(la))
        return east, north, up

    def geo_to_enu(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        o = _ecef(self.lat, self.lon, self.alt)
        p = _ecef(lat, lon, alt)
        d = (p[0] - o[0], p[1] - o[1], p[2] - o[2])
        return tuple(sum(a * b for a, b in zip(axis, d)) for axis in self._axes())

    def enu_to_geo(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        o = _ecef(self.lat, self.lon, self.alt)
        east, north, up = self._axes()
        p = [o[i] + e * east[i] + n * north[i] + u * up[i] for i in range(3)]
        return _geodetic(*p)

    def geo_to_map(self, lat: float, lon: float) -> tuple[float, float]:
        e, n, _ = self.geo_to_enu(lat, lon, self.alt)
        return e / self.size_e, n / self.size_n

    def map_to_enu(self, x: float, y: float) -> tuple[float, float]:
        return x * self.size_e, y * self.size_n


def _bind_exclusively(conn) -> None:
    """Gives a pymavlink `udpin` connection a loopback port of its own.

    pymavlink binds `udpin` sockets with SO_REUSEADDR, and Linux may then hand two sockets
    that bind port 0 the *same* port: two fake vehicles would share one address (and the
    mission one link). A socket bound without it gets a port that no other socket holds.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    conn.port.close()
    conn.port = sock
    conn.fd = sock.fileno()


@dataclass
class Received:
    """One frame the vehicle received: when (time.monotonic()), from whom, what."""

    at: float
    src_system: int
    src_component: int
    msg: object

    @property
    def type(self) -> str:
        return self.msg.get_type()


class FakeVehicle:
    """One vehicle on its own loopback UDP port, run by a background thread.

    `role` is "copter" (an agent) or "target". How it answers commands (MAV_CMD ids):
    - `drop_first_ack`: the first COMMAND_ACK of each is lost on the way back; the command
      itself is carried out, as when a real ACK is lost on the radio;
    - `lose_ack(msg)`: the same for every COMMAND_LONG for which it returns true;
    - `ignore`: neither carried out nor answered (a vehicle deaf to that command);
    - `deny`: answered MAV_RESULT_DENIED, not carried out;
    - `refuse_modes`: ArduCopter modes that DO_SET_MODE is DENIED for (say, RTL without home);
    - `in_progress`: {command: seconds}: answered IN_PROGRESS at once, ACCEPTED that much later.
    `silent` makes a vehicle that listens and never answers; `mute(seconds)` silences it for
    a while mid-flight (it goes on flying).

    On the wire: by default the vehicle listens on its own port and answers whoever spoke
    (swarmctl's `udpout:` link, in `self.link`). With `gcs_port` it speaks first, to a
    swarmctl `udpin:127.0.0.1:gcs_port` link that many vehicles share. `mavlink1` makes it
    send MAVLink 1 frames; `signing_key` (32 bytes) signs what it sends and makes it reject
    unsigned or badly signed input (counted in `bad_frames`).
    """

    def __init__(
        self,
        sysid: int,
        frame: MapFrame,
        base: tuple[float, float],
        role: str = "copter",
        drop_first_ack: tuple[int, ...] = (),
        lose_ack=None,
        ignore: tuple[int, ...] = (),
        deny: tuple[int, ...] = (),
        refuse_modes: tuple[int, ...] = (),
        in_progress: dict[int, float] | None = None,
        silent: bool = False,
        gcs_port: int | None = None,
        mavlink1: bool = False,
        signing_key: bytes | None = None,
        speed_mps: float = 60.0,
        climb_mps: float = 25.0,
    ):
        self.sysid = sysid
        self.frame = frame
        self.role = role
        self.silent = silent
        self.speed = speed_mps
        self.climb = climb_mps
        self._drop = {int(c) for c in drop_first_ack}
        self._lose_ack = lose_ack
        self._ignore = {int(c) for c in ignore}
        self._deny = {int(c) for c in deny}
        self._refuse_modes = {int(m) for m in refuse_modes}
        self._in_progress = dict(in_progress or {})
        self._acks_due: list[tuple[float, int, int]] = []
        self._muted_until = 0.0
        self.bad_frames = 0
        if gcs_port is None:
            self.conn = mavutil.mavlink_connection(
                "udpin:127.0.0.1:0", source_system=sysid, source_component=1, dialect="ardupilotmega"
            )
            _bind_exclusively(self.conn)
            self.port = self.conn.port.getsockname()[1]
            self.link = f"udpout:127.0.0.1:{self.port}"
            self._speaks_first = False
        else:
            self.conn = mavutil.mavlink_connection(
                f"udpout:127.0.0.1:{gcs_port}", source_system=sysid, source_component=1, dialect="ardupilotmega"
            )
            self.port = None
            self.link = f"udpin:127.0.0.1:{gcs_port}"
            self._speaks_first = True
        if mavlink1:
            send = self.conn.mav.send
            self.conn.mav.send = lambda msg, force_mavlink1=False: send(msg, force_mavlink1=True)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)

        self._lock = threading.Lock()
        self._received: list[Received] = []
        self.mode = STABILIZE
        self.armed = False
        self.home = frame.map_to_enu(*base)
        self.east, self.north = self.home
        self.up = 0.0
        self.takeoff_alt: float | None = None
        self.target: tuple[float, float, float] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"fake-vehicle-{sysid}", daemon=True)

    def mute(self, seconds: float) -> None:
        """Sends nothing for `seconds` from now (still listens, still flies)."""
        self._muted_until = time.monotonic() + seconds

    # ---- lifecycle ----

    def start(self) -> "FakeVehicle":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.conn.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ---- what the tests read ----

    def received(self, type_: str | None = None) -> list[Received]:
        with self._lock:
            frames = list(self._received)
        return [r for r in frames if type_ is None or r.type == type_]

    def commands(self, command: int | None = None) -> list[Received]:
        return [r for r in self.received("COMMAND_LONG") if command is None or r.msg.command == command]

    def wait_for(self, predicate, timeout: float, what: str):
        """Polls `predicate()` until it returns something truthy; fails after `timeout` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(0.02)
        raise AssertionError(f"vehicle {self.sysid}: timed out after {timeout} s waiting for {what}")

    @property
    def on_ground(self) -> bool:
        return self.up <= 0.05

    # ---- the vehicle ----

    def _run(self) -> None:
        period = {"hb": 0.5, "pos": 0.1, "gps": 0.25, "ext": 0.5, "sys": 0.5}
        due = {k: 0.0 for k in period}
        last = time.monotonic()
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.01)
            now = time.monotonic()
            if msg is not None and msg.get_type() == "BAD_DATA":
                self.bad_frames += 1
            elif msg is not None:
                with self._lock:
                    self._received.append(Received(now, msg.get_srcSystem(), msg.get_srcComponent(), msg))
                if not self.silent:
                    self._handle(msg)
            self._move(now - last)
            last = now
            # pymavlink's udpin answers the address that spoke to it: nothing to send to before
            # swarmctl's first frame.
            if self.silent or not (self._speaks_first or self.conn.clients) or now < self._muted_until:
                continue
            for due_ack in [a for a in self._acks_due if a[0] <= now]:
                self._acks_due.remove(due_ack)
                self.conn.mav.command_ack_send(due_ack[1], due_ack[2])
            for k, p in period.items():
                if now >= due[k]:
                    due[k] = now + p
                    self._send(k)

    def _handle(self, msg) -> None:
        t = msg.get_type()
        if t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._on_position_target(msg)
            return
        if t == "PARAM_REQUEST_READ" and msg.target_system in (0, self.sysid) and self.role == "copter":
            # ArduCopter answers with PARAM_VALUE; 4.7 names the GCS sysid MAV_GCS_SYSID.
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
            params = {"FS_GCS_ENABLE": 1.0, "MAV_GCS_SYSID": 255.0}
            if name in params and time.monotonic() >= self._muted_until:
                index = list(params).index(name)
                self.conn.mav.param_value_send(name.encode(), params[name], mavlink.MAV_PARAM_TYPE_INT16, len(params), index)
            return
        if t != "COMMAND_LONG" or msg.target_system not in (0, self.sysid):
            return
        cmd = msg.command
        if cmd in self._ignore:
            return
        result = mavlink.MAV_RESULT_DENIED if cmd in self._deny else self._carry_out(msg)
        if cmd in self._drop:
            self._drop.discard(cmd)
            return
        if self._lose_ack is not None and self._lose_ack(msg):
            return
        if cmd in self._in_progress and result == mavlink.MAV_RESULT_ACCEPTED:
            self._acks_due.append((time.monotonic() + self._in_progress[cmd], cmd, result))
            result = mavlink.MAV_RESULT_IN_PROGRESS
        if time.monotonic() >= self._muted_until:
            self.conn.mav.command_ack_send(cmd, result)

    def _carry_out(self, msg) -> int:
        """Does what ArduCopter would do with the command; returns the MAV_RESULT."""
        cmd = msg.command
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            mode = int(round(msg.param2))
            if mode not in (STABILIZE, GUIDED, LOITER, RTL, LAND) or mode in self._refuse_modes:
                return mavlink.MAV_RESULT_DENIED
            self.mode = mode
            if mode in (RTL, LAND):
                self.target = None
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                if not (self.mode == GUIDED or self.armed):
                    return mavlink.MAV_RESULT_DENIED
                self.armed = True
            elif self.on_ground:
                self.armed = False
            else:
                return mavlink.MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not (self.armed and self.mode == GUIDED):
                return mavlink.MAV_RESULT_DENIED
            self.takeoff_alt = float(msg.param7)
        elif cmd not in (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE):
            return mavlink.MAV_RESULT_UNSUPPORTED
        return mavlink.MAV_RESULT_ACCEPTED

    def _on_position_target(self, m) -> None:
        # ArduCopter follows position targets in GUIDED only, and only once airborne.
        if m.target_system == self.sysid and self.mode == GUIDED and self.armed:
            e, n, _ = self.frame.geo_to_enu(m.lat_int * 1e-7, m.lon_int * 1e-7, self.frame.alt)
            self.target = (e, n, float(m.alt))

    def _move(self, dt: float) -> None:
        if self.role != "copter" or dt <= 0:
            return

        def toward(cur, goal, rate):
            step = rate * dt
            return goal if abs(goal - cur) <= step else cur + math.copysign(step, goal - cur)

        def horizontal_to(goal_e, goal_n):
            de, dn = goal_e - self.east, goal_n - self.north
            d = math.hypot(de, dn)
            step = self.speed * dt
            if d <= step:
                self.east, self.north = goal_e, goal_n
            else:
                self.east += de / d * step
                self.north += dn / d * step

        if not self.armed:
            return
        if self.mode == GUIDED:
            if self.target is not None:
                horizontal_to(self.target[0], self.target[1])
                self.up = toward(self.up, self.target[2], self.climb)
            elif self.takeoff_alt is not None:
                self.up = toward(self.up, self.takeoff_alt, self.climb)
        elif self.mode == RTL:
            horizontal_to(*self.home)
            self.up = toward(self.up, 0.0, self.climb)
        elif self.mode == LAND:
            self.up = toward(self.up, 0.0, self.climb)
        if self.mode in (RTL, LAND) and self.on_ground:
            self.up = 0.0
            self.armed = False
            self.takeoff_alt = None

    def _send(self, what: str) -> None:
        mav = self.conn.mav
        lat, lon, _ = self.frame.enu_to_geo(self.east, self.north, 0.0)
        if what == "hb":
            if self.role == "copter":
                base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if self.armed:
                    base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
                mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, self.mode, status)
            else:
                mav.heartbeat_send(
                    mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_ACTIVE,
                )
        elif what == "gps":
            mav.gps_raw_int_send(
                int(time.monotonic() * 1e6), mavlink.GPS_FIX_TYPE_3D_FIX, int(lat * 1e7), int(lon * 1e7),
                int((self.frame.alt + self.up) * 1000), 80, 120, 0, 0, 14,
            )
        elif what == "pos":
            mav.global_position_int_send(
                int(time.monotonic() * 1000) & 0xFFFFFFFF, int(round(lat * 1e7)), int(round(lon * 1e7)),
                int((self.frame.alt + self.up) * 1000), int(self.up * 1000), 0, 0, 0, 0,
            )
        elif what == "ext" and self.role == "copter":
            if self.on_ground and not self.armed:
                landed = mavlink.MAV_LANDED_STATE_ON_GROUND
            elif self.mode in (RTL, LAND):
                landed = mavlink.MAV_LANDED_STATE_LANDING
            elif self.takeoff_alt is not None and self.up < 0.9 * self.takeoff_alt:
                landed = mavlink.MAV_LANDED_STATE_TAKEOFF
            else:
                landed = mavlink.MAV_LANDED_STATE_IN_AIR
            mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_MC, landed)
        elif what == "sys" and self.role == "copter":
            # As ArduCopter: the prearm-check bit present, enabled and (here always) healthy.
            prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
            mav.sys_status_send(prearm, prearm, prearm, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)
