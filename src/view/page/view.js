// swarmctl live view: draws the frames of /api/events on one canvas.
//
// Everything drawn per vehicle goes onto the canvas in batches (one path per style), so a
// thousand vehicles cost a handful of draw calls; only the side table is DOM, and only for
// small swarms. `window.swarmView` and the data-* attributes of #counts expose what is shown,
// for tests. `?bench` redraws on every animation frame (the benchmark measures frames/s).
"use strict";
(() => {
  const STALE_AFTER_S = 3; // a vehicle not heard for this long (mission seconds) is greyed
  const NO_DATA_AFTER_S = 2; // no frame for this long: the banner says so, everything greys
  const TRAIL_POINTS = 40;
  const TABLE_MAX = 40; // above this many vehicles the side panel shows counts by state
  const bench = new URLSearchParams(location.search).has("bench");

  const view = (window.swarmView = {
    vehicles: 0, agents: 0, targets: 0, inGraph: 0, stale: 0,
    linked: null, pathNow: false, tick: 0, stage: "connecting", endReason: null,
    frames: 0, messages: 0, lastSeq: 0, drawMsTotal: 0, noDataS: 0, errors: 0, control: false,
  });

  const $ = (id) => document.getElementById(id);
  const canvas = $("map");
  const ctx = canvas.getContext("2d");
  const strip = $("strip");
  const sctx = strip.getContext("2d");

  let frame = null;
  let lastMessageAt = 0;
  let dirty = true;
  let stripKey = "";
  let panelAt = 0;
  let bannerText = "";
  const trails = new Map();
  const started = performance.now();

  const key = (v) => v.network + ":" + v.sysid;

  function onFrame(f) {
    frame = f;
    lastMessageAt = performance.now();
    view.messages++;
    view.lastSeq = f.seq;
    const seen = new Set();
    for (const v of f.vehicles) {
      if (!v.pos_m) continue;
      const k = key(v);
      seen.add(k);
      let tr = trails.get(k);
      if (!tr) trails.set(k, (tr = []));
      const n = tr.length;
      const [x, y] = v.pos_m;
      if (n === 0 || Math.abs(tr[n - 2] - x) + Math.abs(tr[n - 1] - y) > 0.5) {
        tr.push(x, y);
        if (tr.length > 2 * TRAIL_POINTS) tr.splice(0, tr.length - 2 * TRAIL_POINTS);
      }
    }
    for (const k of trails.keys()) if (!seen.has(k)) trails.delete(k);
    let agents = 0, targets = 0, inGraph = 0, stale = 0;
    for (const v of f.vehicles) {
      if (v.kind === "agent") agents++; else targets++;
      if (v.in_graph) inGraph++;
      if (isStale(v)) stale++;
    }
    Object.assign(view, {
      vehicles: f.vehicles.length, agents, targets, inGraph, stale,
      linked: f.linked, pathNow: !!(f.paths && f.paths.length), tick: f.tick, stage: f.stage, endReason: f.end_reason,
    });
    updateHeader(f);
    const c = $("counts");
    c.dataset.vehicles = f.vehicles.length;
    c.dataset.agents = agents;
    c.dataset.targets = targets;
    c.dataset.inGraph = inGraph;
    c.dataset.stale = stale;
    c.dataset.tick = f.tick;
    c.dataset.linked = f.linked === null ? "unknown" : f.linked ? "linked" : "unlinked";
    c.dataset.stage = f.stage;
    c.textContent = `${f.vehicles.length} vehicles (${agents} agents, ${targets} targets) · ${inGraph} in the graph · ${f.links_total} links · ${stale} stale`;
    const now = performance.now();
    if (now - panelAt > 250) {
      panelAt = now;
      updatePanel(f);
    }
    dirty = true;
  }

  const isStale = (v) => v.age_s === null || v.age_s > STALE_AFTER_S;

  function setBadge(id, text, cls) {
    const el = $(id);
    if (el.textContent !== text) el.textContent = text;
    el.className = "badge" + (cls ? " " + cls : "");
  }

  function updateHeader(f) {
    const m = f.map;
    const title = `swarmctl · ${m.mission}`;
    if ($("title").textContent !== title) $("title").textContent = title;
    document.title = title;
    setBadge("stage", f.stage === "done" ? `done: ${f.end_reason || ""}` : f.stage);
    setBadge("tick", `tick ${f.tick}/${m.episode_steps}`);
    if (f.linked === null) setBadge("linked", "T1-T2 -");
    else setBadge("linked", f.linked ? "T1-T2 linked" : "T1-T2 unlinked", f.linked ? "good" : "bad");
    const n = f.coverage.length;
    setBadge("coverage-text", n ? `coverage ${Math.round((100 * f.covered) / n)}% (${f.covered}/${n})` : "coverage -");
    $("source").textContent = `${m.source} · ${m.policy} · t ${f.t.toFixed(0)} s · range ${m.comm_range_m.toFixed(0)} m`;
  }

  function flags(v) {
    const out = [];
    if (v.lost) out.push("lost");
    if (v.overridden) out.push("pilot");
    if (v.failsafe) out.push("failsafe");
    if (v.fallback) out.push("fallback");
    return out;
  }

  function updatePanel(f) {
    const tbody = $("vehicles").tBodies[0];
    const summary = $("summary");
    if (f.vehicles.length <= TABLE_MAX) {
      $("vehicles").hidden = false;
      summary.textContent = "";
      const rows = f.vehicles.map((v) => {
        const tr = document.createElement("tr");
        const fl = flags(v);
        if (isStale(v)) tr.className = "stale";
        else if (fl.length) tr.className = "flag";
        const cells = [
          v.network ? `${v.network}:${v.sysid}` : String(v.sysid),
          v.role,
          v.phase + (fl.length ? ` (${fl.join(", ")})` : ""),
          v.mode || "-",
          v.alt_m === null ? "-" : `${v.alt_m.toFixed(0)} m`,
          v.age_s === null ? "never" : `${v.age_s.toFixed(1)} s`,
        ];
        for (const c of cells) {
          const td = document.createElement("td");
          td.textContent = c;
          tr.appendChild(td);
        }
        return tr;
      });
      tbody.replaceChildren(...rows);
    } else {
      $("vehicles").hidden = true;
      const by = new Map();
      let fb = 0;
      for (const v of f.vehicles) {
        by.set(v.phase, (by.get(v.phase) || 0) + 1);
        if (v.fallback) fb++;
      }
      const parts = [...by.entries()].sort((a, b) => b[1] - a[1]).map(([p, n]) => `${p}: ${n}`);
      parts.push(`fallback at the last decision: ${fb}`);
      summary.textContent = parts.join(" · ");
    }
  }

  function niceStep(extent) {
    const raw = extent / 5;
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
    return 10 * p;
  }

  function fit() {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) {
      canvas.width = w;
      canvas.height = h;
    }
    return dpr;
  }

  function draw(noData) {
    const t0 = performance.now();
    const dpr = fit();
    const W = canvas.width, H = canvas.height;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#e9ebe6";
    ctx.fillRect(0, 0, W, H);
    if (!frame) return;
    const m = frame.map;
    const [mw, mh] = m.size_m;
    const pad = 28 * dpr;
    const s = Math.min((W - 2 * pad) / mw, (H - 2 * pad) / mh);
    const ox = (W - mw * s) / 2, oy = (H - mh * s) / 2;
    const X = (x) => ox + x * s;
    const Y = (y) => oy + (mh - y) * s;

    ctx.fillStyle = "#fff";
    ctx.fillRect(ox, oy, mw * s, mh * s);
    // grid
    const step = niceStep(Math.max(mw, mh));
    ctx.strokeStyle = "#eee";
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let x = step; x < mw; x += step) { ctx.moveTo(X(x), Y(0)); ctx.lineTo(X(x), Y(mh)); }
    for (let y = step; y < mh; y += step) { ctx.moveTo(X(0), Y(y)); ctx.lineTo(X(mw), Y(y)); }
    ctx.stroke();
    ctx.strokeStyle = "#333";
    ctx.strokeRect(ox, oy, mw * s, mh * s);
    // geofence
    const [[fx0, fy0], [fx1, fy1]] = m.fence_m;
    ctx.setLineDash([6 * dpr, 4 * dpr]);
    ctx.strokeStyle = "#c0392b";
    ctx.lineWidth = 1.5 * dpr;
    ctx.strokeRect(X(fx0), Y(fy1), (fx1 - fx0) * s, (fy1 - fy0) * s);
    ctx.setLineDash([]);

    const vs = frame.vehicles;
    const n = vs.length;
    const r = (n <= 50 ? 6 : n <= 300 ? 4 : 2.6) * dpr;
    const grey = noData;

    // trails
    ctx.lineWidth = 1 * dpr;
    ctx.strokeStyle = grey ? "rgba(120,120,120,0.25)" : "rgba(31,119,180,0.28)";
    ctx.beginPath();
    for (const v of vs) {
      if (v.kind !== "agent") continue;
      const tr = trails.get(key(v));
      if (!tr || tr.length < 4) continue;
      ctx.moveTo(X(tr[0]), Y(tr[1]));
      for (let i = 2; i < tr.length; i += 2) ctx.lineTo(X(tr[i]), Y(tr[i + 1]));
    }
    ctx.stroke();
    ctx.strokeStyle = grey ? "rgba(120,120,120,0.35)" : "rgba(90,90,90,0.45)";
    ctx.beginPath();
    for (const v of vs) {
      if (v.kind !== "target") continue;
      const tr = trails.get(key(v));
      if (!tr || tr.length < 4) continue;
      ctx.moveTo(X(tr[0]), Y(tr[1]));
      for (let i = 2; i < tr.length; i += 2) ctx.lineTo(X(tr[i]), Y(tr[i + 1]));
    }
    ctx.stroke();

    // links
    ctx.strokeStyle = grey ? "rgba(150,150,150,0.5)" : "rgba(100,130,160,0.55)";
    ctx.lineWidth = 1 * dpr;
    ctx.beginPath();
    for (const [a, b] of frame.links) {
      const p = vs[a].pos_m, q = vs[b].pos_m;
      if (!p || !q) continue;
      ctx.moveTo(X(p[0]), Y(p[1]));
      ctx.lineTo(X(q[0]), Y(q[1]));
    }
    ctx.stroke();
    // the paths joining the targets (T1-T2 with two; with K, each joined target's path to
    // the first target of its component)
    const paths = (frame.paths || []).filter((p) => p.length > 1);
    if (paths.length) {
      ctx.strokeStyle = grey ? "#999" : "#2ca02c";
      ctx.lineWidth = 4 * dpr;
      ctx.lineJoin = "round";
      ctx.beginPath();
      for (const path of paths) {
        path.forEach((i, k) => {
          const p = vs[i].pos_m;
          if (p) k === 0 ? ctx.moveTo(X(p[0]), Y(p[1])) : ctx.lineTo(X(p[0]), Y(p[1]));
        });
      }
      ctx.stroke();
    }

    // vehicles, one batch per style
    const groups = new Map();
    let targetNo = 0;
    const add = (style, v) => {
      let g = groups.get(style);
      if (!g) groups.set(style, (g = []));
      g.push(v);
    };
    for (const v of vs) {
      if (!v.pos_m) continue;
      if (v.kind === "target") {
        add(grey || isStale(v) ? "t-stale" : targetNo === 0 ? "t1" : "t2", v);
        targetNo++;
        continue;
      }
      if (grey || (isStale(v) && !v.lost)) add("stale", v);
      else if (v.lost) add("lost", v);
      else if (v.overridden) add("pilot", v);
      else if (v.failsafe) add("failsafe", v);
      else if (v.in_graph) add("relaying", v);
      else add("other", v);
      if (v.fallback && !grey) add("fallback", v);
    }
    const fills = { relaying: "#1f77b4", other: "#9bb7d4", pilot: "#9467bd", failsafe: "#ff7f0e", stale: "#bbbbbb" };
    for (const [style, list] of groups) {
      ctx.beginPath();
      if (style === "t1" || style === "t2" || style === "t-stale") {
        const h = r * 1.6;
        for (const v of list) ctx.rect(X(v.pos_m[0]) - h, Y(v.pos_m[1]) - h, 2 * h, 2 * h);
        ctx.fillStyle = style === "t1" ? "#2ca02c" : style === "t2" ? "#d62728" : "#aaa";
        ctx.fill();
        ctx.strokeStyle = "#222";
        ctx.lineWidth = 1 * dpr;
        ctx.stroke();
        continue;
      }
      const rr = style === "fallback" ? r + 2.5 * dpr : r;
      for (const v of list) {
        const x = X(v.pos_m[0]), y = Y(v.pos_m[1]);
        ctx.moveTo(x + rr, y);
        ctx.arc(x, y, rr, 0, 2 * Math.PI);
      }
      if (style === "lost") {
        ctx.fillStyle = "#fff";
        ctx.fill();
        ctx.strokeStyle = "#888";
        ctx.lineWidth = 1.5 * dpr;
        ctx.stroke();
      } else if (style === "fallback") {
        ctx.strokeStyle = "#e6b800";
        ctx.lineWidth = 2 * dpr;
        ctx.stroke();
      } else {
        ctx.fillStyle = fills[style];
        ctx.fill();
      }
    }
    // labels for small swarms
    if (n <= 60) {
      ctx.font = `${11 * dpr}px system-ui, sans-serif`;
      ctx.fillStyle = grey ? "#888" : "#222";
      ctx.textBaseline = "middle";
      for (const v of vs) {
        if (!v.pos_m) continue;
        const label = v.kind === "target" ? v.role.replace("target ", "") : `${v.sysid} ${v.phase}${v.mode ? " " + v.mode : ""}`;
        ctx.fillText(label, X(v.pos_m[0]) + r * 1.8 + 2 * dpr, Y(v.pos_m[1]));
      }
    }
    // scale bar
    const bar = niceStep(mw);
    ctx.strokeStyle = "#222";
    ctx.lineWidth = 2 * dpr;
    ctx.beginPath();
    const bx = ox + 8 * dpr, by = oy + mh * s - 10 * dpr;
    ctx.moveTo(bx, by);
    ctx.lineTo(bx + bar * s, by);
    ctx.stroke();
    ctx.font = `${11 * dpr}px system-ui, sans-serif`;
    ctx.fillStyle = "#222";
    ctx.textBaseline = "bottom";
    ctx.fillText(bar >= 1000 ? `${bar / 1000} km` : `${bar} m`, bx, by - 3 * dpr);
    view.drawMsTotal += performance.now() - t0;
  }

  function drawStrip() {
    if (!frame) return;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(strip.clientWidth * dpr));
    const h = Math.max(1, Math.round(strip.clientHeight * dpr));
    const k = `${frame.coverage.length}:${w}:${h}`;
    if (k === stripKey) return;
    stripKey = k;
    strip.width = w;
    strip.height = h;
    const cov = frame.coverage;
    const cells = Math.max(frame.map.episode_steps, cov.length, 1);
    const cw = w / cells;
    sctx.fillStyle = "#eee";
    sctx.fillRect(0, 0, w, h);
    const colors = { "1": "#2ca02c", "0": "#d62728", "-": "#999" };
    for (const c of ["1", "0", "-"]) {
      sctx.fillStyle = colors[c];
      sctx.beginPath();
      for (let i = 0; i < cov.length; i++) if (cov[i] === c) sctx.rect(i * cw, 0, Math.max(cw, 1), h);
      sctx.fill();
    }
  }

  function updateBanner(now) {
    let text = "";
    const since = lastMessageAt ? (now - lastMessageAt) / 1000 : (now - started) / 1000;
    view.noDataS = since;
    if (since > NO_DATA_AFTER_S) {
      const n = Math.floor(since);
      text = frame && frame.stage === "done"
        ? `The run is over (${frame.end_reason || "ended"}); no data for ${n} s.`
        : `No data for ${n} s: swarmctl stopped sending (it ended, or the connection dropped). Retrying; vehicles are greyed.`;
    }
    if (text !== bannerText) {
      bannerText = text;
      $("banner").textContent = text;
      $("banner").hidden = !text;
      dirty = true;
    }
    return !!text;
  }

  function loop(now) {
    const noData = updateBanner(now);
    if (dirty || bench) {
      dirty = false;
      draw(noData);
      drawStrip();
      view.frames++;
    }
    requestAnimationFrame(loop);
  }

  function setupControl() {
    const btn = $("end");
    btn.hidden = false;
    let armedUntil = 0;
    let timer = 0;
    const disarm = () => {
      armedUntil = 0;
      btn.classList.remove("armed");
      btn.textContent = "End mission…";
    };
    btn.addEventListener("click", async () => {
      if (performance.now() > armedUntil) {
        armedUntil = performance.now() + 5000;
        btn.classList.add("armed");
        btn.textContent = "Click again within 5 s: every vehicle gets its end action";
        clearTimeout(timer);
        timer = setTimeout(disarm, 5000);
        return;
      }
      clearTimeout(timer);
      btn.disabled = true;
      btn.textContent = "Ending the mission…";
      try {
        const r = await fetch("/api/end", { method: "POST", headers: { "X-Swarmctl-Confirm": "end-mission" } });
        btn.textContent = r.ok ? "End requested: vehicles are sent their end action" : `Refused: ${await r.text()}`;
      } catch (e) {
        btn.textContent = `Request failed: ${e}`;
        btn.disabled = false;
      }
    });
  }

  fetch("/api/info")
    .then((r) => r.json())
    .then((info) => {
      view.control = !!info.control;
      if (info.control) setupControl();
    })
    .catch(() => view.errors++);

  const es = new EventSource("/api/events");
  es.addEventListener("state", (ev) => {
    try {
      onFrame(JSON.parse(ev.data));
    } catch (e) {
      view.errors++;
    }
  });
  window.addEventListener("resize", () => { dirty = true; stripKey = ""; });
  requestAnimationFrame(loop);
})();
