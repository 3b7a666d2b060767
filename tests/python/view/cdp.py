"""A minimal Chrome DevTools Protocol client over `--remote-debugging-pipe` (stdlib only).

Chromium started with `--remote-debugging-pipe` reads JSON commands, each ended by a NUL
byte, from its fd 3 and writes responses and events the same way to its fd 4: no port, no
WebSocket. `Browser` starts headless Chromium with every host but loopback unresolvable,
opens one page (a flattened session), records every network request the page makes, and
offers what the view tests need: navigate, evaluate, wait_for (always with a limit),
screenshot.
"""

import base64
import fcntl
import json
import os
import shutil
import subprocess
import tempfile
import threading
import time


def find_chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


class CdpError(RuntimeError):
    pass


class Browser:
    def __init__(self, width=1400, height=900, timeout=30.0):
        exe = find_chromium()
        if not exe:
            raise CdpError("no chromium on PATH (Debian: apt-get install chromium)")
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="swarmctl-view-chromium-")
        # Two pipes; the child's ends are moved to fd 3 (commands in) and fd 4 (replies out).
        cmd_r, cmd_w = os.pipe()
        out_r, out_w = os.pipe()
        hi_cmd_r = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10)
        hi_out_w = fcntl.fcntl(out_w, fcntl.F_DUPFD, 10)
        os.close(cmd_r)
        os.close(out_w)

        def child_fds():
            os.dup2(hi_cmd_r, 3)
            os.dup2(hi_out_w, 4)

        args = [
            exe,
            "--headless=new",
            "--no-sandbox",  # CI runs as root
            "--disable-gpu",
            "--remote-debugging-pipe",
            f"--user-data-dir={self.profile}",
            f"--window-size={width},{height}",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-extensions",
            "--disable-sync",
            "--metrics-recording-only",
            # Every name but loopback fails to resolve: the page must need nothing else.
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1, EXCLUDE localhost",
            "about:blank",
        ]
        self.proc = subprocess.Popen(
            args, preexec_fn=child_fds, pass_fds=(3, 4), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
        os.close(hi_cmd_r)
        os.close(hi_out_w)
        self.wfile = os.fdopen(cmd_w, "wb", buffering=0)
        self.rfd = out_r
        self.next_id = 0
        self.replies = {}
        self.events = []
        self.requests = []  # every URL the page requested
        self.cond = threading.Condition()
        self.closed = False
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page.enable", "Network.enable", "Runtime.enable"):
            self.call(domain, session=self.session)
        self.call("Emulation.setDeviceMetricsOverride", session=self.session, width=width, height=height, deviceScaleFactor=1, mobile=False)

    def _read(self):
        buf = b""
        while True:
            try:
                chunk = os.read(self.rfd, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self.cond:
                    self.closed = True
                    self.cond.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                msg = json.loads(raw)
                with self.cond:
                    if "id" in msg:
                        self.replies[msg["id"]] = msg
                    else:
                        if msg.get("method") == "Network.requestWillBeSent":
                            self.requests.append(msg["params"]["request"]["url"])
                        self.events.append(msg)
                    self.cond.notify_all()

    def call(self, method, session=None, timeout=None, **params):
        with self.cond:
            self.next_id += 1
            mid = self.next_id
        msg = {"id": mid, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self.wfile.write(json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + (timeout or self.timeout)
        with self.cond:
            while mid not in self.replies:
                left = deadline - time.monotonic()
                if left <= 0 or self.closed:
                    raise CdpError(f"{method}: no reply within {timeout or self.timeout} s" + (" (chromium exited)" if self.closed else ""))
                self.cond.wait(left)
            reply = self.replies.pop(mid)
        if "error" in reply:
            raise CdpError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def navigate(self, url):
        self.call("Page.navigate", session=self.session, url=url)

    def evaluate(self, expression):
        r = self.call("Runtime.evaluate", session=self.session, expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise CdpError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait_for(self, expression, timeout, what=None, interval=0.1):
        """Waits until `expression` is truthy in the page; fails after `timeout` seconds with
        the expression's last value."""
        deadline = time.monotonic() + timeout
        last = None
        while time.monotonic() < deadline:
            try:
                last = self.evaluate(expression)
            except CdpError as e:
                last = str(e)
            if last:
                return last
            time.sleep(interval)
        raise AssertionError(f"{what or expression}: not true within {timeout} s (last value {last!r})")

    def screenshot(self, path):
        data = self.call("Page.captureScreenshot", session=self.session, format="png")["data"]
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))

    def close(self):
        try:
            self.call("Browser.close", timeout=5)
        except CdpError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        shutil.rmtree(self.profile, ignore_errors=True)
