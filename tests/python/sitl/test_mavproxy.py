"""MAVProxy (from PyPI) connects to a swarm-sitl vehicle non-interactively and reports its
mode and position."""
import os
import re
import shutil
import subprocess
import sys
import threading
import time


def mavproxy_command():
    exe = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    assert exe, "mavproxy.py is not installed (pip install MAVProxy)"
    return [sys.executable, exe]


def test_mavproxy_reports_mode_and_position(sitl_factory, tmp_path):
    s = sitl_factory("--vehicles", "2", "--gps-lock", "0", "--ekf-ready", "0")
    tcp = s.vehicles[1]["tcp"]
    cmd = mavproxy_command() + [
        "--master", f"tcp:{tcp}", "--non-interactive", "--state-basedir", str(tmp_path),
        "--cmd", "watch GLOBAL_POSITION_INT",
    ]
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []

    def reader():
        for line in p.stdout:
            lines.append(line.rstrip())

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    deadline = time.monotonic() + 60
    mode = position = None
    try:
        while time.monotonic() < deadline and not (mode and position):
            time.sleep(0.2)
            for line in list(lines):
                if mode is None and re.search(r"\bMode STABILIZE\b", line):
                    mode = line
                if position is None and "GLOBAL_POSITION_INT" in line and "lat" in line:
                    position = line
    finally:
        p.terminate()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
    out = "\n".join(lines[-40:])
    assert mode, f"MAVProxy did not report the mode:\n{out}"
    assert position, f"MAVProxy did not report a position:\n{out}"
    lat = int(re.search(r"lat\s*:\s*(-?\d+)", position).group(1))
    assert abs(lat / 1e7 - (-35.3632)) < 0.01, position
    assert any("online system 2" in line for line in lines), out


class Console:
    """MAVProxy with its console on a pipe: commands in, printed lines out."""

    def __init__(self, tcp, cwd):
        cmd = mavproxy_command() + ["--master", f"tcp:{tcp}", "--state-basedir", str(cwd)]
        self.p = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line.rstrip())

    def send(self, command):
        self.p.stdin.write(command + "\n")
        self.p.stdin.flush()

    def wait_for(self, pattern, timeout=40, since=0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.lines[since:]:
                m = re.search(pattern, line)
                if m:
                    return m
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy never printed /{pattern}/:\n" + "\n".join(self.lines[-30:]))

    def close(self):
        try:
            self.send("exit")
        except OSError:
            pass
        try:
            self.p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.p.kill()


def test_mavproxy_flies_a_vehicle_in_guided_from_its_console(sitl_factory, tmp_path):
    s = sitl_factory("--vehicles", "3", "--gps-lock", "0", "--ekf-ready", "0", "--speedup", "2")
    c = Console(s.vehicles[2]["tcp"], tmp_path)
    try:
        c.wait_for(r"online system 3")
        c.wait_for(r"Mode STABILIZE")
        c.send("mode GUIDED")
        c.wait_for(r"Mode GUIDED")
        c.send("arm throttle")
        c.wait_for(r"\bARMED\b")
        c.send("takeoff 10")
        c.wait_for(r"NAV_TAKEOFF: ACCEPTED")
        c.send("watch GLOBAL_POSITION_INT")
        start = len(c.lines)
        c.wait_for(r"relative_alt : (9[5-9]\d\d|10[0-4]\d\d)\b", since=start)
        # MAVProxy's "guided LAT LON ALT" (a MISSION_ITEM_INT with current = 2): fly 30 m north.
        m = c.wait_for(r"lat : (-?\d+), lon : (\d+)", since=start)
        lat = int(m.group(1)) / 1e7 + 30 / 111320
        lon = int(m.group(2)) / 1e7
        c.send("watch")
        c.send(f"guided {lat:.7f} {lon:.7f} 12")
        c.send("watch GLOBAL_POSITION_INT")
        start = len(c.lines)
        target = int(round(lat * 1e7))
        deadline = time.monotonic() + 60
        arrived = False
        while time.monotonic() < deadline and not arrived:
            for line in c.lines[start:]:
                g = re.search(r"lat : (-?\d+),.*relative_alt : (-?\d+)", line)
                if g and abs(int(g.group(1)) - target) < 100 and abs(int(g.group(2)) - 12000) < 600:
                    arrived = True
            time.sleep(0.2)
        assert arrived, "\n".join(c.lines[-20:])
    finally:
        c.close()
