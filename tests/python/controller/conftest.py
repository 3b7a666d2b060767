"""Fixtures of the controller harness: the swarmctl binary, missions over loopback, runs.

The binary comes from `SWARMCTL_BIN` (scripts/ci.d/40-controller.sh builds it and sets
it); without it the suite looks for the cargo build in `$CARGO_TARGET_DIR` or
`${SWARMCTL_CACHE:-~/.cache/swarmctl}/target`. Every mission is written to a temporary
directory with one `udpout:127.0.0.1:PORT` link per vehicle, PORT being a fake vehicle's
OS-chosen port; every wait has a timeout.
"""

from __future__ import annotations

import os
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from fake_vehicle import FakeVehicle, MapFrame

REPO = Path(__file__).resolve().parents[3]

# The map the tests fly over: ArduPilot's SITL home (CMAC), 300 m x 200 m.
FRAME = MapFrame(lat=-35.363261, lon=149.165230, alt=584.0, size_e=300.0, size_n=200.0)
AGENT_BASES = [(0.1, 0.42), (0.1, 0.52), (0.1, 0.62)]
AGENT_ALTITUDES = [20.0, 25.0, 30.0]
# The targets stand outside a tight geofence around the agents' bases, so that the policy
# asks for waypoints beyond it and the clamping shows on the wire.
TARGET_BASES = [(0.3, 0.15), (0.8, 0.9)]
GEOFENCE = {"min": (0.07, 0.38), "max": (0.3, 0.66), "min_altitude_m": 10.0, "max_altitude_m": 60.0}


def swarmctl_binary() -> Path:
    if os.environ.get("SWARMCTL_BIN"):
        return Path(os.environ["SWARMCTL_BIN"])
    cache = Path(os.environ.get("SWARMCTL_CACHE", Path.home() / ".cache" / "swarmctl"))
    target = Path(os.environ.get("CARGO_TARGET_DIR", cache / "target"))
    return target / "debug" / "swarmctl"


@pytest.fixture(scope="session")
def swarmctl_bin() -> Path:
    path = swarmctl_binary()
    if not path.is_file() or not os.access(path, os.X_OK):
        pytest.fail(f"no swarmctl binary at {path}: build it (cargo build -p swarmctl) or set SWARMCTL_BIN")
    return path


def write_mission(
    path: Path,
    agents: list[tuple[int, str, tuple[float, float], float]],
    targets: list[tuple[int, str]],
    decision_period_s: float = 0.3,
    episode_steps: int = 8,
    end_action: str = "rtl",
    policy: str = "heuristic",
) -> Path:
    """A mission file: agents as (sysid, link, base, altitude_m), targets as (sysid, link)."""
    lines = [
        "name: controller-harness",
        "map:",
        f"  origin: {{lat: {FRAME.lat}, lon: {FRAME.lon}, alt: {FRAME.alt}}}",
        f"  size_m: [{FRAME.size_e}, {FRAME.size_n}]",
        "task:",
        "  comm_range: 0.25",
        "  step: 0.05",
        f"  episode_steps: {episode_steps}",
        f"  decision_period_s: {decision_period_s}",
        "agents:",
    ]
    for sysid, link, base, alt in agents:
        lines.append(f"  - {{sysid: {sysid}, link: \"{link}\", base: [{base[0]}, {base[1]}], altitude_m: {alt}}}")
    lines += ["targets:", "  nodes:"]
    for sysid, link in targets:
        lines.append(f"    - {{sysid: {sysid}, link: \"{link}\"}}")
    g = GEOFENCE
    lines += [
        f"policy: {policy}",
        "geofence:",
        f"  min: [{g['min'][0]}, {g['min'][1]}]",
        f"  max: [{g['max'][0]}, {g['max'][1]}]",
        f"  min_altitude_m: {g['min_altitude_m']}",
        f"  max_altitude_m: {g['max_altitude_m']}",
        f"end_action: {end_action}",
        "",
    ]
    path.write_text("\n".join(lines))
    return path


@dataclass
class Swarm:
    """Fake agents and targets, started, with the mission that points swarmctl at them."""

    agents: list[FakeVehicle]
    targets: list[FakeVehicle]
    mission: Path

    @property
    def vehicles(self) -> list[FakeVehicle]:
        return self.agents + self.targets

    def stop(self) -> None:
        for v in self.vehicles:
            v.stop()


def start_swarm(
    tmp: Path,
    n_agents: int = 3,
    agent_options: dict[int, dict] | None = None,
    **mission_options,
) -> Swarm:
    """Starts `n_agents` fake copters (sysids 1..) and two fake targets (101, 102)."""
    agent_options = agent_options or {}
    agents = [
        FakeVehicle(i + 1, FRAME, AGENT_BASES[i], **agent_options.get(i + 1, {})).start() for i in range(n_agents)
    ]
    targets = [FakeVehicle(101 + k, FRAME, TARGET_BASES[k], role="target").start() for k in range(2)]
    mission = write_mission(
        tmp / "mission.yaml",
        [(a.sysid, a.link, AGENT_BASES[i], AGENT_ALTITUDES[i]) for i, a in enumerate(agents)],
        [(t.sysid, t.link) for t in targets],
        **mission_options,
    )
    return Swarm(agents, targets, mission)


@dataclass
class Run:
    """A swarmctl process and where its output goes."""

    proc: subprocess.Popen
    run_dir: Path
    stdout_path: Path
    stderr_path: Path
    started: float = field(default_factory=time.monotonic)

    def wait(self, timeout: float) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"swarmctl still running after {timeout} s\nstderr:\n{self.stderr}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=10)

    @property
    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    @property
    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")


def launch_swarmctl(binary: Path, mission: Path, run_dir: Path, workdir: Path, *args: str) -> Run:
    """Starts `swarmctl fly --mission M --quiet --run-dir DIR ARGS...` in `workdir`."""
    workdir.mkdir(parents=True, exist_ok=True)
    out, err = workdir / f"{run_dir.name}.out", workdir / f"{run_dir.name}.err"
    cmd = [str(binary), "fly", "--mission", str(mission), "--quiet", "--run-dir", str(run_dir), *args]
    with open(out, "wb") as o, open(err, "wb") as e:
        proc = subprocess.Popen(cmd, stdout=o, stderr=e, stdin=subprocess.DEVNULL, cwd=workdir)
    return Run(proc, run_dir, out, err)


@pytest.fixture
def launch(swarmctl_bin, tmp_path):
    """`launch(mission, *args)` starts swarmctl (see `launch_swarmctl`); killed at teardown."""
    runs: list[Run] = []

    def start(mission: Path, *args: str) -> Run:
        run = launch_swarmctl(swarmctl_bin, mission, tmp_path / f"run-{len(runs)}", tmp_path, *args)
        runs.append(run)
        return run

    yield start
    for r in runs:
        r.kill()
