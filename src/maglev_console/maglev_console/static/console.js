// The maglev console page: one WebSocket of decimated frames (server.py), uPlot charts
// over the last `window` seconds, the actions as POST /api/action.
"use strict";

const MODES = ["IDLE", "LIFTOFF", "LEVITATE", "LANDING", "ESTOP", "FAULT"];
const LEVELS = ["OK", "WARN", "ERROR", "STALE"];
const MM = 1e3;

const state = { window: 10, names: {}, data: {}, snapshot: null, tmax: -Infinity, drawPending: false,
                modeShown: null, fresh: [], framesPending: [] };
// the wall clock in ms (sub-ms), the time base of the server's time.time() and of the stamps
const wallMs = () => performance.timeOrigin + performance.now();
// what the latency measurement reads (maglev_console.measure), wall clock ms: each click and
// each mode shown with the times of its hops; points: s from each plotted point's sample time
// to the redraw that first drew it; hops: the newest sample of each frame on its way
const stats = { clicks: [], modeShown: [], points: [], hops: [], frames: 0, redraws: 0 };
const charts = {};
window.maglevConsole = { state, stats, charts };

const $ = (id) => document.getElementById(id);

// -- series ------------------------------------------------------------------------------
function resetSeries(name) {
  const n = (state.names[name] || []).length;
  state.data[name] = { t: [], v: Array.from({ length: n }, () => []) };
}

// display units: m -> mm for the positions, A and V as they are
const SCALE = { estimate: MM, truth: MM, slider: MM, reference: MM, coil: 1 };

function appendSeries(name, cols, fresh) {
  if (!state.data[name]) resetSeries(name);
  const d = state.data[name], k = SCALE[name] || 1;
  for (let i = 0; i < cols.t.length; i++) {
    d.t.push(cols.t[i]);
    if (fresh) state.fresh.push(cols.t[i]);
    for (let j = 0; j < d.v.length; j++) d.v[j].push(cols.v[j][i] * k);
  }
  const last = d.t.length ? d.t[d.t.length - 1] : -Infinity;
  let cut = 0;
  while (cut < d.t.length && d.t[cut] < last - state.window) cut++;
  if (cut) { d.t.splice(0, cut); d.v.forEach((c) => c.splice(0, cut)); }
}

function table(name) {
  const d = state.data[name];
  return d && d.t.length ? [d.t, ...d.v] : null;
}

// -- charts ------------------------------------------------------------------------------
// each chart: its lines as [series, column, label, colour, y scale, dash]
const CHARTS = {
  position: { title: "ball position (mm): estimate, ground truth dashed", lines: [
    ["estimate", 0, "x est", "#1f77b4", "mm"], ["estimate", 1, "y est", "#d62728", "mm"],
    ["estimate", 2, "z est", "#2ca02c", "mm"],
    ["truth", 0, "x true", "#1f77b4", "mm", [4, 4]], ["truth", 1, "y true", "#d62728", "mm", [4, 4]],
    ["truth", 2, "z true", "#2ca02c", "mm", [4, 4]]] },
  coil: { title: "coil current (A, left) and voltage (V, right)", lines: [
    ["coil", 0, "current A", "#9467bd", "A"], ["coil", 1, "voltage V", "#ff7f0e", "V"]] },
  slider: { title: "slider position (mm) and its reference (dashed)", lines: [
    ["slider", 0, "ys", "#d62728", "mm"], ["slider", 1, "zs", "#2ca02c", "mm"],
    ["reference", 0, "ys ref", "#d62728", "mm", [4, 4]], ["reference", 1, "zs ref", "#2ca02c", "mm", [4, 4]]] },
};

function makeChart(key) {
  const spec = CHARTS[key];
  const el = $("plot-" + key);
  const yScales = [...new Set(spec.lines.map((l) => l[4]))];
  const opts = {
    title: spec.title, width: Math.max(400, el.clientWidth - 10), height: 220,
    scales: { x: { time: false, range: () => [state.tmax - state.window, state.tmax] } },
    series: [{ label: "t" }, ...spec.lines.map((l) => ({ label: l[2], stroke: l[3], width: 1.3,
      dash: l[5], scale: l[4], spanGaps: true, points: { show: false } }))],
    axes: [{ values: (u, ticks) => ticks.map((t) => (t - state.tmax).toFixed(1) + " s") },
      ...yScales.map((s, i) => ({ scale: s, label: s, side: i ? 1 : 3, grid: { show: i === 0 } }))],
    legend: { live: false },
  };
  const empty = [[], ...spec.lines.map(() => [])];
  charts[key] = new uPlot(opts, empty, el);
}

function chartData(key) {
  const spec = CHARTS[key];
  const names = [...new Set(spec.lines.map((l) => l[0]))].filter((n) => table(n));
  if (!names.length) return [[], ...spec.lines.map(() => [])];
  const tables = names.map(table);
  const joined = tables.length === 1 ? tables[0] : uPlot.join(tables);
  // first column of each series in the joined data
  const first = {}; let off = 1;
  names.forEach((n, i) => { first[n] = off; off += tables[i].length - 1; });
  const empty = new Array(joined[0].length).fill(null);
  return [joined[0], ...spec.lines.map((l) => (l[0] in first ? joined[first[l[0]] + l[1]] : empty))];
}

function draw() {
  state.drawPending = false;
  let newest = -Infinity;
  Object.values(state.data).forEach((d) => { if (d.t.length) newest = Math.max(newest, d.t[d.t.length - 1]); });
  if (!isFinite(newest)) return;
  state.tmax = newest;
  Object.keys(CHARTS).forEach((key) => charts[key].setData(chartData(key)));
  const fresh = state.fresh, frames = state.framesPending;
  state.fresh = []; state.framesPending = [];
  // uPlot draws its canvas in a microtask of its own (queued by setData): this one runs after
  queueMicrotask(() => {
    const drawn = wallMs();
    for (const t of fresh) stats.points.push(drawn / 1e3 - t);
    for (const f of frames) { f.drawn = drawn; stats.hops.push(f); }
    stats.redraws++;
    if (stats.points.length > 200000) stats.points.splice(0, 100000);
    if (stats.hops.length > 20000) stats.hops.splice(0, 10000);
  });
}

// one redraw at the next animation frame after new data (the frames come at 50 Hz: the plots
// refresh at the frames' rate, at most the display's; no timer of its own in the way)
function scheduleDraw() {
  if (state.drawPending) return;
  state.drawPending = true;
  requestAnimationFrame(draw);
}

// -- the rig's state ---------------------------------------------------------------------
function allowed(snap) {
  const st = snap && snap.status, svc = (snap && snap.services) || {};
  const live = !!(snap && snap.connected && st);
  const m = st ? st.mode : -1, moving = !!(st && st.move_active);
  return {
    liftoff: live && m === 0 && svc.liftoff, land: live && (m === 1 || m === 2) && svc.land,
    reset: live && (m === 4 || m === 5) && svc.reset,
    move: live && m === 2 && !moving && svc.move, cancel: live && m === 2 && moving && svc.cancel,
    calibrate: live && m === 2 && !moving && svc.calibrate,
    impulse: live && m !== 4 && m !== 5 && svc.impulse,
  };
}

function fmt(v, digits) { return v === null || v === undefined ? "—" : Number(v).toFixed(digits); }

function render(snap, frame) {
  state.snapshot = snap;
  $("namespace").textContent = snap.namespace;
  const conn = $("connection");
  conn.textContent = snap.connected ? "rig " + snap.namespace + " connected"
    : "waiting for the rig " + snap.namespace + " …";
  conn.className = snap.connected ? "live" : "waiting";
  const st = snap.status;
  const mode = snap.connected && st ? st.mode_name : "—";
  if (mode !== state.modeShown) {
    $("mode").textContent = mode;
    state.modeShown = mode;
    const ch = snap.connected && st && st.mode_changed;  // the status that changed the mode
    stats.modeShown.push({ mode, t: wallMs(), got: frame && frame.got, sent: frame && frame.sent,
      stamp: ch ? ch.stamp * 1e3 : null, rx: ch ? ch.received * 1e3 : null });
  }
  $("law").textContent = st && snap.connected ? "(" + st.levitation_law + ", " + st.servo_law + ")"
    + (st.faults.length ? " faults: " + st.faults.join("; ") : "") : "";
  const ok = allowed(snap);
  for (const [action, yes] of Object.entries(ok)) $("btn-" + action).disabled = !yes;
  const mv = snap.move;
  if (mv) {
    $("progress-bar").value = mv.state === 1 ? 1 : mv.fraction;
    $("progress-state").textContent = "move " + mv.move_id + ": " + mv.state_name + " "
      + (100 * mv.fraction).toFixed(0) + " %, " + mv.time_left.toFixed(2) + " s left";
    $("progress-detail").textContent = (mv.message ? mv.message + "; " : "") + "error "
      + mv.position_error.map((e) => (e * MM).toFixed(2)).join(", ") + " mm, swing "
      + mv.residual_swing.map((e) => (e * MM).toFixed(3)).join(", ") + " mm";
  }
  const tables = JSON.stringify([snap.deadline, st && st.late_estimates, snap.diagnostics]);
  if (tables !== state.tables) {  // the tables change at the nodes' /diagnostics rate
    state.tables = tables;
    renderDeadline(snap);
    renderDiagnostics(snap.diagnostics);
  }
}

function renderDeadline(snap) {
  const d = snap.deadline, st = snap.status, rows = [];
  if (d) {
    rows.push(["on time", d.on_time_fraction === undefined || d.on_time_fraction === null ? "—"
      : (100 * d.on_time_fraction).toFixed(2) + " % over " + fmt(d.window_s, 1) + " s"]);
    if (d.latency_p50_us !== undefined)
      rows.push(["answer latency p50 / p99 / max", fmt(d.latency_p50_us, 0) + " / " + fmt(d.latency_p99_us, 0)
        + " / " + fmt(d.latency_max_us, 0) + " µs"]);
    rows.push(["ticks", d.seq], ["commands missing / late", d.missing_commands + " / " + d.late_commands],
      ["sim overruns", d.overruns]);
  }
  if (st) rows.push(["late estimates (controller)", st.late_estimates]);
  if (!rows.length) rows.push(["—", "no deadline figures yet"]);
  $("deadline").replaceChildren(...rows.map(([k, v]) => {
    const tr = document.createElement("tr");
    tr.append(Object.assign(document.createElement("td"), { textContent: k }),
      Object.assign(document.createElement("td"), { textContent: v }));
    return tr;
  }));
}

function renderDiagnostics(diags) {
  const names = Object.keys(diags).sort();
  $("diagnostics").replaceChildren(...names.map((name) => {
    const d = diags[name], tr = document.createElement("tr");
    tr.dataset.name = name;
    const lvl = Object.assign(document.createElement("td"), { textContent: LEVELS[d.level] || d.level,
      className: "level level-" + d.level });
    tr.append(lvl, Object.assign(document.createElement("td"), { textContent: name }),
      Object.assign(document.createElement("td"), { textContent: d.message }));
    return tr;
  }));
}

// -- actions -----------------------------------------------------------------------------
function number(id, scale) {
  const v = Number($(id).value);
  return $(id).value.trim() === "" || !isFinite(v) ? null : v * scale;
}

async function act(body) {
  const click = { action: body.action, t: wallMs() };
  stats.clicks.push(click);
  const reply = $("reply");
  reply.className = "reply"; reply.textContent = body.action + " …";
  let status = 0, answer = {};
  try {
    const r = await fetch("/api/action", { method: "POST", credentials: "same-origin",
      headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    status = r.status;
    answer = await r.json();
  } catch (e) {
    answer = { ok: false, reason: "no answer from the console: " + e };
  }
  click.replied = wallMs();
  if (answer.times) { click.request = answer.times.request * 1e3; click.answered = answer.times.answered * 1e3; }
  const ok = status === 200 && answer.ok;
  reply.className = "reply " + (ok ? "ok" : "refused");
  const why = answer.reason || answer.error || "";
  reply.textContent = body.action + (ok ? " accepted" : " refused") + (why ? ": " + why : "")
    + (ok && answer.duration ? " (" + answer.duration.toFixed(2) + " s planned)" : "");
  reply.dataset.ok = ok ? "1" : "0";
}

function wire() {
  document.querySelectorAll("button[data-action]").forEach((b) =>
    b.addEventListener("click", () => act({ action: b.dataset.action })));
  $("btn-estop").addEventListener("click", () => act({ action: "estop" }));
  $("btn-move").addEventListener("click", () => act({ action: "move", distance_y: number("move-dy", 1e-3),
    distance_z: number("move-dz", 1e-3), max_speed: number("move-speed", 1e-3) }));
  $("btn-calibrate").addEventListener("click", () => act({ action: "calibrate",
    duration: number("cal-duration", 1), write: $("cal-write").checked }));
  $("btn-impulse").addEventListener("click", () => act({ action: "impulse", force_y: number("imp-fy", 1),
    force_z: number("imp-fz", 1), duration: number("imp-duration", 1e-3) }));
}

// -- the WebSocket -----------------------------------------------------------------------
function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") {
      state.window = msg.window; state.names = msg.names;
      Object.keys(msg.names).forEach((name) => { resetSeries(name); appendSeries(name, msg.history[name]); });
      $("namespace").textContent = msg.namespace;
    } else if (msg.type === "frame") {
      const frame = { got: wallMs(), sent: msg.server_time * 1e3 };
      stats.frames++;
      msg.restarted.forEach(resetSeries);
      let newest = -Infinity, rx = null;
      Object.entries(msg.series).forEach(([name, cols]) => {
        appendSeries(name, cols, true);
        const last = cols.t[cols.t.length - 1];
        if (last > newest) { newest = last; rx = cols.rx; }
      });
      if (isFinite(newest)) state.framesPending.push({ sample: newest * 1e3, rx: rx * 1e3, ...frame });
      render(msg.state, frame);
    }
    scheduleDraw();
  };
  ws.onclose = () => {
    const conn = $("connection");
    conn.textContent = "console connection lost, retrying …"; conn.className = "waiting";
    setTimeout(connect, 1000);
  };
}

Object.keys(CHARTS).forEach(makeChart);
wire();
Object.entries(allowed(null)).forEach(([action, yes]) => { $("btn-" + action).disabled = !yes; });
connect();
