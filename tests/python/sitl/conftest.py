"""Fixtures for the pymavlink / MAVProxy harness of the bundled SITL (`swarm-sitl`).

The SITL binary is taken from $SWARM_SITL_BIN (scripts/ci.d/20-sitl.sh builds it and sets
it). Every SITL runs on OS-chosen loopback ports (`--tcp-base 0 --udp-base 0`) and prints
one JSON line per vehicle with its real ports before `READY`; the fixture reads them, so no
test hard-codes a port. Every wait has a timeout.
"""
import json
import os
import shutil
import subprocess
import tempfile
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

STARTUP_TIMEOUT_S = 30


def sitl_binary():
    path = os.environ.get("SWARM_SITL_BIN") or shutil.which("swarm-sitl")
    if not path or not os.path.exists(path):
        pytest.fail("set SWARM_SITL_BIN to the swarm-sitl binary (scripts/ci.d/20-sitl.sh does)")
    return path


class Sitl:
    """A running swarm-sitl process and its vehicles' endpoints."""

    def __init__(self, *args):
        cmd = [sitl_binary(), "--tcp-base", "0", "--udp-base", "0", *args]
        # Logs go to a file, never to a pipe nobody reads (a full pipe would block the SITL).
        self.log = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self.log, text=True)
        self.vehicles = []
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                self.proc.wait(timeout=10)
                self.log.seek(0)
                err = self.log.read()
                raise RuntimeError(f"swarm-sitl exited before READY: {err}")
            line = line.strip()
            if line == "READY":
                return
            self.vehicles.append(json.loads(line))
        raise RuntimeError("swarm-sitl did not print READY in time")

    def connect(self, index, transport="tcp"):
        v = self.vehicles[index]
        if transport == "tcp":
            m = mavutil.mavlink_connection("tcp:" + v["tcp"], source_system=255, source_component=190)
        else:
            m = mavutil.mavlink_connection("udpout:" + v["udp"], source_system=255, source_component=190)
            # A UDP vehicle answers whoever writes to it.
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.wait_heartbeat(timeout=10)
        assert hb is not None, f"no heartbeat from vehicle {index}"
        return m

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)


@pytest.fixture
def sitl_factory():
    started = []

    def start(*args):
        s = Sitl(*args)
        started.append(s)
        return s

    yield start
    for s in started:
        s.stop()


@pytest.fixture
def sitl(sitl_factory):
    """Three copters and the two targets, GPS lock and EKF ready after 1 s (ArduCopter's EKF
    takes about 40 s; these tests want a quick arm), five times real time."""
    return sitl_factory("--vehicles", "3", "--targets", "2", "--gps-lock", "1", "--ekf-ready", "1", "--speedup", "5")
