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
    s = sitl_factory("--vehicles", "2", "--gps-lock", "0")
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
