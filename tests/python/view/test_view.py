"""The live view in a real browser: headless Chromium (Debian's package) on the page that
`swarmctl sim --serve`, `replay --serve` and `view-demo` serve from the binary.

Chromium resolves no host but loopback (cdp.Browser), and every request the page makes is
recorded and checked to go to the swarmctl it was opened from. The benchmark prints frames
per second; no test asserts a time.

SWARMCTL_BIN: the binary under test. SWARMCTL_VIEW_OUT: a directory to keep screenshots in.
"""

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import threading
import time

import pytest

import cdp

SWARMCTL = os.environ.get("SWARMCTL_BIN", "swarmctl")
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
OUT = os.environ.get("SWARMCTL_VIEW_OUT")


class Served:
    """A swarmctl process serving the view: its address (read from stderr) and its exit."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([SWARMCTL, *args], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines = queue.Queue()
        self.stderr = []
        threading.Thread(target=self._pump, daemon=True).start()
        self.url = None
        deadline = time.monotonic() + 30
        while self.url is None:
            try:
                line = self.lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no 'live view at' line within 30 s: {self.stderr}")
            m = re.search(r"live view at (http://[0-9.:]+/)", line)
            if m:
                self.url = m.group(1)

    def _pump(self):
        for line in self.proc.stderr:
            self.stderr.append(line)
            self.lines.put(line)

    def wait(self, timeout):
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"swarmctl did not exit within {timeout} s: {''.join(self.stderr[-20:])}")

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)


@pytest.fixture
def browser():
    b = cdp.Browser()
    yield b
    b.close()


def shot(b, name):
    if OUT:
        os.makedirs(OUT, exist_ok=True)
        b.screenshot(os.path.join(OUT, name))


def only_from(b, url):
    others = [r for r in b.requests if not r.startswith(url)]
    assert b.requests, "the page made no request at all"
    assert not others, f"the page requested more than its own swarmctl: {others}"


def test_a_sim_run_is_shown_live_from_the_binary_alone_then_greys_when_it_ends(browser, tmp_path):
    run_dir = tmp_path / "run"
    s = Served("sim", "--speedup", "20", "--quiet", "--run-dir", str(run_dir), "--serve", "127.0.0.1:0")
    try:
        browser.navigate(s.url)
        browser.wait_for("window.swarmView && swarmView.vehicles === 5", 30, "five vehicles shown")
        assert browser.evaluate("[swarmView.agents, swarmView.targets]") == [3, 2]
        assert browser.evaluate("document.getElementById('counts').dataset.vehicles") == "5"
        assert browser.evaluate("document.getElementById('end').hidden"), "read-only: no End mission button"
        browser.wait_for("swarmView.stage === 'episode' && swarmView.tick >= 1", 120, "the episode's first decision")
        # The paper's mission links the targets for most of the episode (88 % here).
        browser.wait_for("swarmView.linked === true && swarmView.pathNow", 60, "T1-T2 linked, the path drawn")
        assert browser.evaluate("document.getElementById('linked').textContent") == "T1-T2 linked"
        assert browser.evaluate("document.getElementById('counts').dataset.linked") == "linked"
        browser.wait_for("swarmView.tick >= 40", 60, "decision 40")
        shot(browser, "view-sim-3-agents.png")
        assert browser.evaluate("swarmView.errors") == 0
        assert s.wait(180) == 0, "".join(s.stderr[-20:])
        # The stream stopped with the run: the page says so and greys the vehicles.
        banner = browser.wait_for("!document.getElementById('banner').hidden && document.getElementById('banner').textContent", 15, "the no-data banner")
        assert "no data for" in banner and "episode complete" in banner, banner
        assert browser.evaluate("swarmView.stage") == "done"
        only_from(browser, s.url)
    finally:
        s.stop()

    # The same run replayed through the same page, and its figure drawn again identically.
    original = (run_dir / "trajectory.svg").read_text()
    r = Served("replay", str(run_dir), "--speed", "400", "--serve", "127.0.0.1:0")
    try:
        # Leave the first page (its stream retries the ended run) before counting requests.
        browser.navigate("about:blank")
        time.sleep(0.5)
        browser.requests.clear()
        browser.navigate(r.url)
        browser.wait_for("window.swarmView && swarmView.vehicles === 5 && swarmView.stage === 'done'", 60, "the replay played to its end")
        assert browser.evaluate("swarmView.tick") == json.loads((run_dir / "report.json").read_text())["decisions"]
        only_from(browser, r.url)
    finally:
        r.stop()
    shutil.copy(run_dir / "trajectory.svg", tmp_path / "before.svg")
    p = subprocess.run([SWARMCTL, "replay", str(run_dir), "--svg"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (run_dir / "trajectory.svg").read_text() == original, "replay --svg draws the run's figure as the run did"


def test_end_mission_from_the_page_needs_two_clicks_and_brings_every_agent_down(browser, tmp_path):
    run_dir = tmp_path / "run"
    s = Served("sim", "--speedup", "20", "--quiet", "--run-dir", str(run_dir), "--serve", "127.0.0.1:0", "--serve-control")
    try:
        browser.navigate(s.url)
        browser.wait_for("swarmView.control && !document.getElementById('end').hidden", 30, "the End mission button")
        browser.wait_for("swarmView.stage === 'episode' && swarmView.tick >= 3", 120, "decision 3")
        browser.evaluate("document.getElementById('end').click()")
        assert "armed" in browser.evaluate("document.getElementById('end').className")
        time.sleep(1.0)
        assert s.proc.poll() is None, "one click ends nothing"
        browser.evaluate("document.getElementById('end').click()")
        browser.wait_for("document.getElementById('end').textContent.startsWith('End requested')", 15, "the request accepted")
        assert s.wait(240) == 130, "".join(s.stderr[-20:])
    finally:
        s.stop()
    report = json.loads((run_dir / "report.json").read_text())
    assert report["end_reason"] == "interrupted"
    assert report["decisions"] < 100
    agents = [v for v in report["vehicles"] if v["role"].startswith("agent")]
    assert [v["final_phase"] for v in agents] == ["landed"] * 3, agents
    only_from(browser, s.url)


def test_benchmark_a_1000_vehicle_stream_prints_the_frames_per_second(browser):
    s = Served("view-demo", "--vehicles", "1000", "--serve", "127.0.0.1:0")
    try:
        browser.navigate(s.url + "?bench")
        browser.wait_for("window.swarmView && swarmView.vehicles === 1000 && swarmView.tick >= 2", 30, "1000 vehicles shown")
        seconds = 10.0
        before = browser.evaluate("[swarmView.frames, swarmView.messages, swarmView.drawMsTotal]")
        t0 = time.monotonic()
        time.sleep(seconds)
        after = browser.evaluate("[swarmView.frames, swarmView.messages, swarmView.drawMsTotal, swarmView.inGraph, swarmView.stale]")
        dt = time.monotonic() - t0
        frames, messages, draw_ms = after[0] - before[0], after[1] - before[1], after[2] - before[2]
        links = browser.evaluate("document.getElementById('counts').textContent")
        print(
            f"\nview benchmark (headless chromium, software rendering): 1000 vehicles, {links}\n"
            f"  frames drawn: {frames / dt:.1f} per second; mean draw {draw_ms / max(frames, 1):.2f} ms per frame\n"
            f"  stream: {messages / dt:.1f} frames per second received (the server renders at most 10)"
        )
        shot(browser, "view-1000-vehicles.png")
        assert frames > 0 and messages > 0
        assert browser.evaluate("swarmView.errors") == 0
        only_from(browser, s.url)
    finally:
        s.stop()
    assert s.proc.returncode == 0, "".join(s.stderr[-20:])
