"""THE BENCHMARK'S REFERENCE ONLY -- not part of swarmctl, never used to fly.

A pymavlink + onnxruntime controller doing, per tick, the work swarmctl does for N vehicles,
so `benches/reference.rs` (`scripts/bench-reference`) can measure both under the same
telemetry in one run:

  receive and parse GLOBAL_POSITION_INT (pymavlink), keep each vehicle's latest position
  (vehicle i = system i % 254 + 1, component i // 254 + 1); every 250 ms: the one-hop graph
  (comm range), the shipped DGN bundle per agent (encoder.onnx per node, agent.onnx per agent
  with its LSTM state; the inputs of crates/dgn-runtime), the greedy action, one step towards
  it as a waypoint, and one SET_POSITION_TARGET_GLOBAL_INT per vehicle sent over UDP.

Before listening it checks the bundle's golden.json (latents, Q-values and their greedy
actions) so the comparison is of equal work. Prints `port P`, then after --seconds one JSON
line: frames parsed, seconds, tick count and tick latency p50/p99/max in ms.
"""

import argparse
import json
import math
import os
import select
import socket
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
import onnxruntime as ort  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

PERIOD = 0.25
ORIGIN = (-35.363261, 149.165230)
SIZE_M = 300.0
EARTH_R = 6378137.0
TARGETS = [(0.2, 0.3), (0.8, 0.6)]
POSITION_ONLY = 0x0DF8
DEGREE_CAP = 16  # bridging::observation::DEGREE_CAP
M64 = (1 << 64) - 1


def tiebreak(node: int) -> float:
    """bridging::observation::tiebreak: observation v3's column 1 for agent ``node``."""
    z = ((node + 1) * 0x9E3779B97F4A7C15) & M64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    z ^= z >> 31
    return (z >> 40) / float(1 << 24)


def session(path):
    opts = ort.SessionOptions()
    # One thread, as tract runs: the comparison is of one core's work per decision.
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    return ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])


class Dgn:
    def __init__(self, bundle):
        self.manifest = json.load(open(os.path.join(bundle, "manifest.json")))
        nf = self.manifest["node_features"]
        self.offset = np.array(nf["offset"], dtype=np.float32)
        self.scale = np.array(nf["scale"], dtype=np.float32)
        self.k = self.manifest["neighborhood"]["size"]
        self.encoder = session(os.path.join(bundle, self.manifest["models"]["encoder"]["file"]))
        self.agent = session(os.path.join(bundle, self.manifest["models"]["agent"]["file"]))
        self.signs = self.manifest["actions"]["signs"]

    def encode(self, raw, mask):
        """raw: K x 9 raw features, mask: K bools -> latent (the runtime's normalization)."""
        m = np.asarray(mask, dtype=np.float32)
        x = (np.asarray(raw, dtype=np.float32) - self.offset) * self.scale * m[:, None]
        return self.encoder.run(None, {"features": x[None], "mask": m[None]})[0][0]

    def step(self, latents, mask, h, c):
        q, h2, c2 = self.agent.run(None, {"latents": latents[None], "mask": np.asarray(mask, dtype=np.float32)[None], "h": h[None], "c": c[None]})
        return q[0], h2[0], c2[0]


def argmax(q):
    best = 0
    for a in range(1, len(q)):
        if q[a] > q[best]:
            best = a
    return best


def golden_check(dgn, bundle):
    g = json.load(open(os.path.join(bundle, "golden.json")))
    tol = g["tolerance"]
    for e in g["encoder"]:
        raw = np.array(e["raw_features"], dtype=np.float32)
        mask = [v > 0.5 for v in e["mask"]]
        lat = dgn.encode(raw, mask)
        if np.max(np.abs(lat - np.array(e["latent"], dtype=np.float32))) > tol:
            sys.exit("reference: encoder disagrees with golden.json")
    for a in g["agent"]:
        q, h, c = dgn.step(np.array(a["latents"], dtype=np.float32).reshape(dgn.k, -1), [v > 0.5 for v in a["mask"]], np.array(a["h"], dtype=np.float32), np.array(a["c"], dtype=np.float32))
        if np.max(np.abs(q - np.array(a["q"], dtype=np.float32))) > tol or argmax(q) != argmax(a["q"]):
            sys.exit("reference: agent disagrees with golden.json (Q-values or greedy action)")
    return len(g["encoder"]), len(g["agent"])


def to_map(lat, lon):
    x = math.radians(lon - ORIGIN[1]) * EARTH_R * math.cos(math.radians(ORIGIN[0])) / SIZE_M
    y = math.radians(lat - ORIGIN[0]) * EARTH_R / SIZE_M
    return x, y


def to_geo(x, y):
    lat = ORIGIN[0] + math.degrees(y * SIZE_M / EARTH_R)
    lon = ORIGIN[1] + math.degrees(x * SIZE_M / (EARTH_R * math.cos(math.radians(ORIGIN[0]))))
    return lat, lon


def graph(pos, active, rng):
    """One-hop neighbours (dist <= range) of every node, ascending, from a grid of cells."""
    cells = {}
    for v, p in enumerate(pos):
        if active[v]:
            cells.setdefault((int(math.floor(p[0] / rng)), int(math.floor(p[1] / rng))), []).append(v)
    adj = [[] for _ in pos]
    r2 = rng * rng
    for (cx, cy), members in cells.items():
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for u in cells.get((cx + dx, cy + dy), ()):
                    pu = pos[u]
                    for v in members:
                        if u != v:
                            d = (pu[0] - pos[v][0]) ** 2 + (pu[1] - pos[v][1]) ** 2
                            if d <= r2:
                                adj[v].append(u)
    for a in adj:
        a.sort()
    return adj


def bounded(pos, adj, v, k):
    """Self first, then neighbours ascending; past k, the k-1 nearest (ties: lower index)."""
    others = adj[v]
    if len(others) + 1 > k:
        pv = pos[v]
        others = sorted(others, key=lambda u: (math.dist(pv, pos[u]), u))[: k - 1]
        others.sort()
    return [v] + others


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--bundle", required=True)
    args = ap.parse_args()
    n = args.vehicles
    dgn = Dgn(args.bundle)
    golden_check(dgn, args.bundle)
    task = dgn.manifest["task"]
    comm_range, step = task["comm_range"], task["step"]
    k = dgn.k
    observation = dgn.manifest.get("observation", "v1")
    hd = dgn.manifest["models"]["agent"]["inputs"][0]["shape"][2]
    lstm = dgn.manifest["models"]["agent"]["inputs"][2]["shape"][1]
    h = np.zeros((n, lstm), dtype=np.float32)
    c = np.zeros((n, lstm), dtype=np.float32)
    last_action = [4] * n

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    to = None
    latest = [None] * n
    frames = 0
    ticks = []
    print(f"port {sock.getsockname()[1]}", flush=True)

    start = time.monotonic()
    next_tick = start
    while time.monotonic() - start < args.seconds:
        now = time.monotonic()
        if now >= next_tick:
            at = now
            while next_tick <= now:  # a late tick skips the ones it covered (tokio's Skip)
                next_tick += PERIOD
            active = [l is not None for l in latest] + [True, True]
            if not any(active[:n]):
                continue
            pos = [to_map(*l) if l is not None else (0.5, 0.5) for l in latest] + TARGETS
            adj = graph(pos, active, comm_range)
            members = [bounded(pos, adj, v, k) if active[v] else None for v in range(n + 2)]

            def features(u):
                if u < n:
                    kind, act = 0.0, float(last_action[u])
                else:
                    kind, act = 1.0, 0.0
                # Column 1: the node id (observation v1), its degree, capped (v2), or an
                # agent's tie-break (v3; 0 for a target).
                if observation == "v3":
                    col1 = tiebreak(u) if u < n else 0.0
                elif observation == "v2":
                    col1 = float(min(len(adj[u]), DEGREE_CAP))
                else:
                    col1 = float(u + 1)
                return [kind, col1, pos[u][0], pos[u][1], act, TARGETS[0][0], TARGETS[0][1], TARGETS[1][0], TARGETS[1][1]]

            latents = [None] * (n + 2)
            for v in range(n + 2):
                if members[v] is None:
                    continue
                raw = np.zeros((k, 9), dtype=np.float32)
                mask = [False] * k
                for s, u in enumerate(members[v]):
                    raw[s] = features(u)
                    mask[s] = True
                latents[v] = dgn.encode(raw, mask)
            for i in range(n):
                if not active[i]:
                    continue
                lat = np.zeros((k, hd), dtype=np.float32)
                mask = [False] * k
                for s, u in enumerate(members[i]):
                    lat[s] = latents[u]
                    mask[s] = True
                q, h[i], c[i] = dgn.step(lat, mask, h[i], c[i])
                a = argmax(q)
                last_action[i] = a
                sx, sy = dgn.signs[a]
                x = min(max(pos[i][0] + step * sx, 0.0), 1.0)
                y = min(max(pos[i][1] + step * sy, 0.0), 1.0)
                glat, glon = to_geo(x, y)
                msg = tx.set_position_target_global_int_encode(0, i % 254 + 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POSITION_ONLY, round(glat * 1e7), round(glon * 1e7), 20.0, 0, 0, 0, 0, 0, 0, 0, 0)
                if to is not None:
                    sock.sendto(msg.pack(tx), to)
            ticks.append(time.monotonic() - at)
            continue
        ready, _, _ = select.select([sock], [], [], max(0.0, next_tick - now))
        if not ready:
            continue
        while True:
            try:
                data, frm = sock.recvfrom(2048)
            except BlockingIOError:
                break
            to = frm
            for m in rx.parse_buffer(data) or ():
                if m.get_msgId() == mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                    i = (m.get_srcComponent() - 1) * 254 + m.get_srcSystem() - 1
                    if 0 <= i < n:
                        latest[i] = (m.lat * 1e-7, m.lon * 1e-7)
                        frames += 1
            if time.monotonic() >= next_tick:
                break
    seconds = time.monotonic() - start

    def q(p):  # nearest rank, as swarmctl::flight::latency::exact
        s = sorted(ticks)
        return 1e3 * s[max(0, math.ceil(p * len(s)) - 1)] if s else float("nan")

    print(json.dumps({"frames": frames, "seconds": seconds, "ticks": len(ticks), "tick_p50_ms": q(0.5), "tick_p99_ms": q(0.99), "tick_max_ms": 1e3 * max(ticks) if ticks else float("nan")}), flush=True)


if __name__ == "__main__":
    main()
