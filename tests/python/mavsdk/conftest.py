"""Fixtures for the MAVSDK suite: PX4's own SDK flies the bundled SITL's PX4 personality.

`swarm-sitl --autopilot px4` runs on OS-chosen loopback ports (`--tcp-base 0 --udp-base 0`)
and prints one JSON line per vehicle before `READY`; MAVSDK (its `mavsdk_server`, started by
`System.connect`, on an OS-chosen gRPC port) connects with `udpout://` to the vehicle's UDP
port, so no test hard-codes a port and suites can run side by side. The binary comes from
$SWARM_SITL_BIN (scripts/ci.d/25-mavsdk.sh sets it). Every wait has a timeout.
"""
import asyncio
import json
import os
import shutil
import socket
import subprocess
import tempfile
import time
import warnings

import pytest

# mavsdk 3.17.4 warns at import that the name now belongs to the native binding (4.x); the
# suite pins the gRPC wrapper on purpose (requirements.txt).
warnings.filterwarnings("ignore", message=".*'mavsdk' package has been renamed.*", category=FutureWarning)
from mavsdk import System  # noqa: E402

STARTUP_TIMEOUT_S = 30
# Simulated seconds per wall second: MAVSDK's setpoints (20 Hz wall) still arrive at 5 Hz
# simulated, well above what COM_OF_LOSS_T (1 s) needs.
SPEEDUP = "4"


def sitl_binary():
    path = os.environ.get("SWARM_SITL_BIN") or shutil.which("swarm-sitl")
    if not path or not os.path.exists(path):
        pytest.fail("set SWARM_SITL_BIN to the swarm-sitl binary (scripts/ci.d/25-mavsdk.sh does)")
    return path


def free_tcp_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Sitl:
    """A running `swarm-sitl --autopilot px4` and its vehicles' endpoints."""

    def __init__(self, *args):
        cmd = [sitl_binary(), "--autopilot", "px4", "--tcp-base", "0", "--udp-base", "0", "--speedup", SPEEDUP, *args]
        self.log = tempfile.TemporaryFile(mode="w+")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self.log, text=True)
        self.vehicles = []
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                self.proc.wait(timeout=10)
                raise RuntimeError(f"swarm-sitl exited before READY: {self.log_text()}")
            line = line.strip()
            if line == "READY":
                return
            self.vehicles.append(json.loads(line))
        raise RuntimeError("swarm-sitl did not print READY in time")

    def log_text(self):
        self.log.seek(0)
        return self.log.read()

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)


async def bounded(aiter, pred, timeout, what):
    """The first item of the async iterator `aiter` for which `pred` holds, within `timeout`
    wall seconds; fails with `what` otherwise."""

    async def scan():
        async for item in aiter:
            if pred(item):
                return item

    try:
        return await asyncio.wait_for(scan(), timeout)
    except asyncio.TimeoutError:
        pytest.fail(f"timed out after {timeout} s waiting for {what}")


async def connect(sitl, index=0, timeout=20):
    """A MAVSDK System connected to vehicle `index` (its own mavsdk_server)."""
    drone = System(port=free_tcp_port())
    await asyncio.wait_for(drone.connect(system_address="udpout://" + sitl.vehicles[index]["udp"]), timeout)
    await bounded(drone.core.connection_state(), lambda s: s.is_connected, timeout, "MAVSDK to discover the vehicle")
    return drone


def stop_server(drone):
    stop = getattr(drone, "_stop_mavsdk_server", None)
    if stop:
        stop()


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
