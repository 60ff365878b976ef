// hydromodal front panel: the EMA page (issue 23).  Plain JavaScript, no build step, no library.
// It shares app.js's stream (control lives with its acknowledgements), client id and E-stop.
// The wireframe is a hand-written 2.5-D orthographic projection on a canvas.
"use strict";
(() => {
const $ = (id) => document.getElementById(id);
const PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22"];
const E = {
  view: "controller", structure: null, structureMsg: null, geometry: null, result: null, live: null,
  job: null, mode: -1, fps: null, drawMs: null, frames: [], polling: false, opened: null, lastState: null,
};
window.hmEma = E;

// ---- talking to the desk -------------------------------------------------------------------
async function post(url, body) {
  let r;
  try {
    r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json", "X-Client": window.hm.client }, body: JSON.stringify(body || {}) });
  } catch (e) { show("not sent: no connection to the controller"); return { ok: false, error: "no connection" }; }
  let j = {};
  try { j = await r.json(); } catch (e) { j = { ok: false, error: "bad reply" }; }
  if (!j.ok) show("refused: " + j.error); else show("");
  return j;
}
async function get(url) {
  try { const r = await fetch(url); return await r.json(); } catch (e) { return null; }
}
function fmt(v, d) { return (v === null || v === undefined || Number.isNaN(v)) ? "—" : Number(v).toFixed(d); }
function fmtG(v, d) { return (v === null || v === undefined) ? "—" : Number(v).toPrecision(d); }

function testRequest() {
  const m = { ...(E.structureMsg || { name: $("ema-bundled").value }) };
  return { ...m, f_lo_hz: $("ema-lo").value, f_hi_hz: $("ema-hi").value, budget_s: $("ema-budget").value,
    line_spacing_hz: $("ema-spacing").value, rest_s: $("ema-rest").value, dwell: $("ema-dwell").checked, survey: $("ema-survey").value };
}

// ---- structure ---------------------------------------------------------------------------
async function chooseStructure(msg) {
  const r = await post("/api/ema/structure", msg);
  if (!r.ok) { $("ema-structure-summary").textContent = "refused: " + r.error; return; }
  E.structureMsg = msg; setStructure(r);
  $("ema-structure-summary").textContent = `${r.file}: ${r.name}, ${r.sensors.length} sensors` +
    (r.geometry.has_geometry ? `, geometry of ${r.geometry.points.length} points, ${r.geometry.lines.length} lines` : ", no geometry (drawn on a line)");
}
function setStructure(desc) {
  E.structure = desc; E.geometry = prepareGeometry(desc.geometry, desc.sensors);
  $("ema-structure-name").textContent = desc.name;
}

// points without coordinates (no geometry in the file) are drawn in a row
function prepareGeometry(g, sensors) {
  if (!g) return null;
  const pts = g.points.map((p, k) => ({ ...p, xyz: p.xyz || [k, 0, 0] }));
  const lines = g.has_geometry ? g.lines : [pts.filter((p) => p.kind === "sensor").map((p) => p.name)];
  const idx = {}; pts.forEach((p, k) => { idx[p.name] = k; });
  const sIdx = {}; (sensors || []).forEach((n, k) => { sIdx[n] = k; });
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (const p of pts) for (let a = 0; a < 3; a++) { lo[a] = Math.min(lo[a], p.xyz[a]); hi[a] = Math.max(hi[a], p.xyz[a]); }
  const size = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-6);
  const centre = lo.map((v, a) => 0.5 * (v + hi[a]));
  const drive = g.driving_point_sensor;
  // which shape entry moves each point: a sensor its own, the mount that of the driving-point sensor
  const shapeIndex = pts.map((p) => p.kind === "sensor" ? sIdx[p.name] : (p.kind === "exciter" && drive ? sIdx[drive] : -1));
  const dirs = pts.map((p) => { const d = p.direction || 0, v = [0, 0, 0]; if (d) v[Math.abs(d) - 1] = Math.sign(d); return v; });
  const segs = [];
  for (const ln of lines) for (let j = 1; j < ln.length; j++) if (ln[j - 1] in idx && ln[j] in idx) segs.push([idx[ln[j - 1]], idx[ln[j]]]);
  return { pts, segs, size, centre, shapeIndex, dirs, has: g.has_geometry };
}

// ---- the wireframe -----------------------------------------------------------------------
const VIEWS = { iso: [-0.35, 0.38], top: [0, Math.PI / 2], side: [0, 0], end: [-Math.PI / 2, 0] };
function projector(G, w, h) {
  const [az, el] = VIEWS[$("ema-view").value] || VIEWS.iso;
  const ca = Math.cos(az), sa = Math.sin(az), ce = Math.cos(el), se = Math.sin(el);
  const rot = (x, y, z) => {
    x -= G.centre[0]; y -= G.centre[1]; z -= G.centre[2];
    const xr = ca * x - sa * y, yr = sa * x + ca * y;  // about z, then tilt about the screen's x
    return [xr, z * ce + yr * se];
  };
  // the undeformed wireframe fills the canvas (a margin for the deformation)
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const p of G.pts) { const [u, v] = rot(...p.xyz); x0 = Math.min(x0, u); x1 = Math.max(x1, u); y0 = Math.min(y0, v); y1 = Math.max(y1, v); }
  const m = 0.12 * G.size;
  const k = Math.min((w - 30) / (x1 - x0 + m), (h - 30) / (y1 - y0 + 2 * m));
  const cx = 0.5 * (x0 + x1), cy = 0.5 * (y0 + y1);
  return (x, y, z) => { const [u, v] = rot(x, y, z); return [w / 2 + k * (u - cx), h / 2 - k * (v - cy)]; };
}
function drawWire(canvas, G, shape, phase, ampShare, undeformed) {
  const t0 = performance.now();
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
  const g = canvas.getContext("2d"); g.setTransform(dpr, 0, 0, dpr, 0, 0); g.clearRect(0, 0, w, h);
  if (!G) { g.fillStyle = "#66707c"; g.fillText("choose a structure", 10, 20); return 0; }
  const P = projector(G, w, h);
  const n = G.pts.length;
  let peak = 0;
  if (shape) for (const v of shape) peak = Math.max(peak, Math.abs(v));
  const scale = shape && peak > 0 ? ampShare * 0.15 * G.size / peak * Math.sin(phase) : 0;
  const rest = new Array(n), moved = new Array(n);
  for (let i = 0; i < n; i++) {
    const p = G.pts[i].xyz; rest[i] = P(p[0], p[1], p[2]);
    const si = G.shapeIndex[i], d = G.dirs[i];
    const u = (shape && si >= 0) ? scale * shape[si] : 0;
    moved[i] = u ? P(p[0] + u * d[0], p[1] + u * d[1], p[2] + u * d[2]) : rest[i];
  }
  if (undeformed && shape) {
    g.strokeStyle = "#c5ccd4"; g.setLineDash([4, 3]); g.lineWidth = 1; g.beginPath();
    for (const [a, b] of G.segs) { g.moveTo(rest[a][0], rest[a][1]); g.lineTo(rest[b][0], rest[b][1]); }
    g.stroke(); g.setLineDash([]);
  }
  g.strokeStyle = "#1f4e79"; g.lineWidth = 2; g.beginPath();
  for (const [a, b] of G.segs) { g.moveTo(moved[a][0], moved[a][1]); g.lineTo(moved[b][0], moved[b][1]); }
  g.stroke();
  const few = n <= 60;
  g.font = "11px sans-serif";
  for (let i = 0; i < n; i++) {
    const p = G.pts[i], [x, y] = moved[i];
    if (p.kind === "exciter") {
      g.fillStyle = G.shapeIndex[i] >= 0 ? "#d0021b" : "#fff"; g.strokeStyle = "#d0021b"; g.lineWidth = 2;
      g.beginPath(); g.moveTo(x, y - 8); g.lineTo(x - 6, y + 4); g.lineTo(x + 6, y + 4); g.closePath(); g.fill(); g.stroke();
    } else if (p.kind === "fixed") {
      g.fillStyle = "#5a6470"; g.fillRect(x - 3, y - 3, 6, 6);
    } else {
      g.fillStyle = "#1f77b4"; g.beginPath(); g.arc(x, y, few ? 4 : 2, 0, 2 * Math.PI); g.fill();
    }
    if (few && p.kind !== "fixed") { g.fillStyle = "#1c2430"; g.fillText(p.name, x + 6, y - 6); }
  }
  return performance.now() - t0;
}

function currentShape() {
  const modes = (E.result && E.result.modes) || [];
  return E.mode >= 0 && E.mode < modes.length ? modes[E.mode].shape : null;
}
let phase = 0, lastT = null;
function animate(t) {
  if (E.view === "ema" && !E.benching) {
    const dt = lastT === null ? 0 : (t - lastT) / 1000; lastT = t;
    const speed = Number($("ema-speed").value) / 100;  // 0..1 -> 0..2 cycles per second
    phase += 2 * Math.PI * 2 * speed * dt;
    const ms = drawWire($("ema-wire"), E.geometry, currentShape(), phase, Number($("ema-amp").value) / 100, $("ema-undeformed").checked);
    E.frames.push(t); while (E.frames.length > 61) E.frames.shift();
    E.drawMs = ms;
    if (E.frames.length > 10) {
      E.fps = 1000 * (E.frames.length - 1) / (E.frames[E.frames.length - 1] - E.frames[0]);
      $("ema-fps").textContent = E.fps.toFixed(0);
    }
  } else lastT = null;
  requestAnimationFrame(animate);
}
// the page's own frame rate with a given wireframe and shape: frames drawn over `ms` (the
// animation's own loop pauses meanwhile); returns {fps, draw_ms} (mean draw time per frame)
E.bench = (geometry, sensors, shape, ms) => new Promise((resolve) => {
  const G = prepareGeometry(geometry, sensors);
  E.benching = true;
  const t = [], draws = []; let ph = 0;
  const step = (now) => {
    ph += 0.1;
    draws.push(drawWire($("ema-wire"), G, shape, ph, 0.5, true)); t.push(now);
    if (now - t[0] < ms) requestAnimationFrame(step);
    else {
      E.benching = false;
      resolve({ fps: 1000 * (t.length - 1) / (t[t.length - 1] - t[0]), draw_ms: draws.reduce((a, b) => a + b, 0) / draws.length, points: G.pts.length, frames: t.length });
    }
  };
  requestAnimationFrame(step);
});

// ---- charts ------------------------------------------------------------------------------
function setup(canvas) {
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.round(w * dpr)) { canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr); }
  const g = canvas.getContext("2d"); g.setTransform(dpr, 0, 0, dpr, 0, 0); g.clearRect(0, 0, w, h);
  g.font = "10px sans-serif"; return { g, w, h };
}
function axes(g, w, h, xlo, xhi, ylo, yhi, log, ylabel) {
  const L = 46, B = 16;
  const X = (x) => L + (w - L - 8) * (x - xlo) / (xhi - xlo);
  const Y = (y) => { const v = log ? Math.log10(Math.max(y, 1e-300)) : y; return h - B - (h - B - 6) * (v - ylo) / (yhi - ylo); };
  g.strokeStyle = "#e2e7ed"; g.fillStyle = "#5a6470"; g.lineWidth = 1;
  for (let j = 0; j <= 4; j++) {
    const v = ylo + (yhi - ylo) * j / 4, y = h - B - (h - B - 6) * j / 4;
    g.beginPath(); g.moveTo(L, y); g.lineTo(w, y); g.stroke();
    g.fillText(log ? "1e" + v.toFixed(1) : v.toPrecision(3), 2, y + 3);
  }
  const nx = 8;
  for (let j = 0; j <= nx; j++) {
    const v = xlo + (xhi - xlo) * j / nx, x = X(v);
    g.beginPath(); g.moveTo(x, 6); g.lineTo(x, h - B); g.stroke(); g.fillText(v.toFixed(1), x - 8, h - 3);
  }
  if (ylabel) g.fillText(ylabel, L + 4, 14);
  return { X, Y };
}
function logRange(arrs) {
  let lo = Infinity, hi = -Infinity;
  for (const a of arrs) for (const row of a || []) for (const v of row || []) if (v > 0) { const l = Math.log10(v); if (l < lo) lo = l; if (l > hi) hi = l; }
  if (!(hi > lo)) return [-6, 0];
  return [Math.floor(lo - 0.2), Math.ceil(hi + 0.2)];
}
function drawFrf() {
  const { g, w, h } = setup($("ema-frf"));
  const R = E.result, L = E.live;
  const src = R ? R.frf : (L && L.frequency_hz ? { frequency_hz: L.frequency_hz, abs: L.abs } : null);
  const points = (!R && L) ? L.points || [] : [];
  const range = R ? R.frequency_hz_range : (E.job ? E.job.range_hz : [Number($("ema-lo").value), Number($("ema-hi").value)]);
  const [ylo, yhi] = logRange([src && src.abs, R && R.frf.fit_abs, points.map((p) => p.abs)]);
  const { X, Y } = axes(g, w, h, range[0], range[1], ylo, yhi, true, "");
  const names = (R && R.sensors) || (E.structure && E.structure.sensors) || [];
  if (src) src.abs.forEach((row, k) => {
    g.fillStyle = PALETTE[k % PALETTE.length];
    const dots = R || src.frequency_hz.length > 400;
    if (!dots) { g.strokeStyle = g.fillStyle; g.lineWidth = 1.2; g.beginPath(); }
    row.forEach((v, j) => { const x = X(src.frequency_hz[j]), y = Y(v); if (dots) g.fillRect(x - 1, y - 1, 2, 2); else (j ? g.lineTo(x, y) : g.moveTo(x, y)); });
    if (!dots) g.stroke();
  });
  if (R && R.frf.fit_abs) R.frf.fit_abs.forEach((row, k) => {
    g.strokeStyle = PALETTE[k % PALETTE.length]; g.lineWidth = 1; g.beginPath();
    row.forEach((v, j) => { const x = X(R.frf.fit_frequency_hz[j]), y = Y(v); j ? g.lineTo(x, y) : g.moveTo(x, y); }); g.stroke();
  });
  for (const p of points) p.abs.forEach((v, k) => { g.fillStyle = PALETTE[k % PALETTE.length]; g.beginPath(); g.arc(X(p.frequency_hz), Y(v), 3, 0, 2 * Math.PI); g.fill(); });
  names.forEach((n, k) => { if (k < 12) { g.fillStyle = PALETTE[k % PALETTE.length]; g.fillText(n, w - 40, 16 + 11 * k); } });
  $("ema-frf-note").textContent = R ? "measured (dots) and fitted (lines)" : (L && L.frequency_hz ? (L.periods ? `live: ${L.periods} period(s) averaged` : "live: the latest whole period (not averaged yet)") + (points.length ? `, ${points.length} stepped points` : "") : (L ? `live: filling the first period ${fmt(100 * (L.filling || 0), 0)} %` : ""));
}
function drawCoherence() {
  const { g, w, h } = setup($("ema-coh"));
  const R = E.result, L = E.live;
  const f = R ? R.frf.frequency_hz : (L && L.frequency_hz);
  const c = R ? R.frf.coherence : (L && L.coherence);
  const range = R ? R.frequency_hz_range : (E.job ? E.job.range_hz : [Number($("ema-lo").value), Number($("ema-hi").value)]);
  const { X, Y } = axes(g, w, h, range[0], range[1], 0, 1, false, "");
  if (!f || !c) { g.fillStyle = "#66707c"; g.fillText("from the second averaged period on", 60, 30); return; }
  c.forEach((row, k) => {
    g.strokeStyle = PALETTE[k % PALETTE.length]; g.lineWidth = 1; g.beginPath(); let pen = false;
    row.forEach((v, j) => { if (v === null || Number.isNaN(v)) { pen = false; return; } const x = X(f[j]), y = Y(v); pen ? g.lineTo(x, y) : g.moveTo(x, y); pen = true; });
    g.stroke();
  });
}
function drawStab() {
  const { g, w, h } = setup($("ema-stab"));
  const R = E.result;
  if (!R) { g.fillStyle = "#66707c"; g.fillText("after the identification", 60, 30); return; }
  const S = R.stabilisation, range = R.frequency_hz_range;
  const orders = S.order.map(Number);
  const omax = Math.max(...orders, 2);
  const { X, Y } = axes(g, w, h, range[0], range[1], 0, omax + 2, false, "model order");
  // the mean |H| behind it, scaled to the plot's height
  if (R.frf.fit_abs) {
    const m = R.frf.fit_frequency_hz.map((_, j) => R.frf.fit_abs.reduce((a, row) => a + row[j], 0) / R.frf.fit_abs.length);
    const lg = m.map((v) => Math.log10(Math.max(v, 1e-300))), lo = Math.min(...lg), hi = Math.max(...lg);
    g.strokeStyle = "#c5ccd4"; g.beginPath();
    lg.forEach((v, j) => { const x = X(R.frf.fit_frequency_hz[j]), y = Y((omax + 1) * (v - lo) / Math.max(hi - lo, 1e-9)); j ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke();
  }
  for (let k = 0; k < S.order.length; k++) {
    const x = X(S.frequency_hz[k]), y = Y(orders[k]);
    if (x < 40 || x > w) continue;
    if (S.stable[k]) { g.fillStyle = "#d62728"; g.beginPath(); g.arc(x, y, 2.5, 0, 2 * Math.PI); g.fill(); }
    else { g.fillStyle = "#9aa3ad"; g.fillRect(x - 1, y - 1, 2, 2); }
  }
  g.strokeStyle = "#1f4e79"; g.setLineDash([3, 3]);
  for (const m of R.modes) { const x = X(m.frequency_hz); g.beginPath(); g.moveTo(x, 6); g.lineTo(x, h - 16); g.stroke(); }
  g.setLineDash([]);
}
function drawMac() {
  const { g, w, h } = setup($("ema-mac"));
  const M = (E.result && E.result.mac) || [];
  const n = M.length; if (!n) { g.fillStyle = "#66707c"; g.fillText("after the identification", 10, 20); return; }
  const s = Math.min(w - 30, h - 20) / n;
  g.font = "10px sans-serif";
  for (let i = 0; i < n; i++) for (let j = 0; j < n; j++) {
    const v = M[i][j], c = Math.round(255 * (1 - v));
    g.fillStyle = `rgb(${c},${Math.round(c * 0.9 + 25)},255)`; g.fillRect(24 + j * s, 4 + i * s, s - 1, s - 1);
    g.fillStyle = v > 0.5 ? "#fff" : "#1c2430"; g.fillText(v.toFixed(2), 24 + j * s + s / 2 - 10, 4 + i * s + s / 2 + 3);
  }
  for (let i = 0; i < n; i++) { g.fillStyle = "#1c2430"; g.fillText(String(i + 1), 8, 4 + i * s + s / 2 + 3); g.fillText(String(i + 1), 24 + i * s + s / 2 - 3, 4 + n * s + 12); }
}
function drawAll() { drawFrf(); drawCoherence(); drawStab(); drawMac(); }

// ---- results -----------------------------------------------------------------------------
function showResult(res, geometryDesc, runName) {
  E.result = res;
  if (geometryDesc) setStructure(geometryDesc);
  const tb = $("ema-modes").querySelector("tbody"); tb.innerHTML = "";
  (res.modes || []).forEach((m, k) => {
    const tr = document.createElement("tr");
    const cells = [m.mode, fmt(m.frequency_hz, 4), fmtG(m.frequency_std_hz, 2), fmt(m.damping_pct, 3), fmtG(m.damping_std_pct, 2),
      m.confidence, fmt(m.mpc, 3), m.dwell_status || "—", (m.flags || []).join(", ") || "—"];
    cells.forEach((v, j) => { const td = document.createElement("td"); td.textContent = v; if (j === 5) td.className = "conf-" + m.confidence; tr.appendChild(td); });
    if (m.dwell_reason) tr.title = m.dwell_reason;
    tr.onclick = () => selectMode(k);
    tb.appendChild(tr);
  });
  const sel = $("ema-mode-select"); sel.innerHTML = "";
  const none = document.createElement("option"); none.value = "-1"; none.textContent = "undeformed"; sel.appendChild(none);
  (res.modes || []).forEach((m, k) => { const o = document.createElement("option"); o.value = String(k); o.textContent = `${k + 1}: ${m.frequency_hz.toFixed(3)} Hz`; sel.appendChild(o); });
  $("ema-modes-note").textContent = `${(res.modes || []).length} modes` + ((res.candidates || []).length ? `, ${res.candidates.length} candidate(s) to measure again` : "") + (runName ? ` — ${runName}` : "");
  const fl = $("ema-flags"); fl.innerHTML = "";
  for (const f of res.flags || []) { const li = document.createElement("li"); li.textContent = `${f.subject}: ${f.message}`; fl.appendChild(li); }
  for (const u of res.unexplained || []) { const li = document.createElement("li"); li.textContent = `unexplained response near ${u.f_center_hz.toFixed(2)} Hz on ${u.sensors.join(", ")}`; fl.appendChild(li); }
  selectMode((res.modes || []).length ? 0 : -1);
  drawAll();
}
function selectMode(k) {
  E.mode = k; $("ema-mode-select").value = String(k);
  $("ema-modes").querySelectorAll("tbody tr").forEach((tr, j) => tr.classList.toggle("sel", j === k));
}
function downloads(run, files) {
  const d = $("ema-downloads"); d.innerHTML = "";
  if (!run || !files || !files.length) return;
  d.appendChild(document.createTextNode("download: "));
  for (const k of ["report", "ema.h5", "uff"]) if (files.includes(k)) {
    const a = document.createElement("a"); a.href = `/api/ema/runs/${encodeURIComponent(run)}/${k}`; a.id = "ema-dl-" + k.replace(".", "");
    a.textContent = k === "uff" ? "UFF" : k; a.setAttribute("download", ""); d.appendChild(a); d.appendChild(document.createTextNode(" "));
  }
}

// ---- progress ----------------------------------------------------------------------------
// the form shows the settings of the test that runs (after a reload, in a second tab)
function fillForm(plan) {
  const st = plan.settings, map = { "ema-lo": plan.range_hz[0], "ema-hi": plan.range_hz[1], "ema-spacing": st.line_spacing_hz,
    "ema-budget": plan.budget_s, "ema-rest": st.rest_s, "ema-survey": st.survey };
  for (const k in map) $(k).value = map[k];
  $("ema-dwell").checked = !!st.dwell;
}
function showJob(j) {
  E.job = j;
  $("ema-state").textContent = j.state; $("ema-stage").textContent = j.stage + (j.stage_n ? ` ${j.stage_i}/${j.stage_n}` : "") + (j.stage_frequency_hz && j.state === "running" ? ` @ ${j.stage_frequency_hz.toFixed(2)} Hz` : "");
  $("ema-rig-used").textContent = fmt(j.rig_time_s, 0); $("ema-rig-left").textContent = fmt(j.rig_time_left_s, 0); $("ema-wall").textContent = fmt(j.wall_s, 0);
  $("ema-bar").style.width = `${Math.min(100, 100 * j.rig_time_s / Math.max(j.most_s, 1))}%`;
  $("ema-message").textContent = j.message || "";
  const r = j.rig;
  $("ema-rig").textContent = r ? `${r.mode}, manifold ${r.manifold_on ? "ON" : "off"}, servovalve ${r.valve_on ? "ON" : "off"}, ` +
    `signal ${r.running ? "running" : "stopped"}, command ${r.command_v.toFixed(3)} V` + (r.trip ? `, TRIP: ${r.trip}` : "") : "—";
  const running = j.state === "running" || j.state === "starting";
  $("ema-start").disabled = running; $("ema-abort").disabled = !running;
}
async function poll() {
  if (E.polling) return; E.polling = true;
  try {
    const s = await get("/api/ema/status?live=1");
    if (s && s.job) {
      showJob(s.job);
      const running = s.job.state === "running" || s.job.state === "starting";
      if (running) { E.live = s.live || null; if (E.result && !E.opened) E.result = null; drawFrf(); drawCoherence(); }
      if (!running && E.lastState !== s.job.state) await loadJob();
      E.lastState = s.job.state;
    }
  } finally { E.polling = false; }
}
async function loadJob() {
  const v = await get("/api/ema/job");
  if (!v || !v.job) return v;
  showJob(v.job);
  if (v.plan && (v.job.state === "running" || v.job.state === "starting")) fillForm(v.plan);
  if (!E.structure || E.structure.name !== v.structure.name || !E.result) setStructure(v.structure);
  if (v.result) { E.opened = null; showResult(v.result, v.structure, v.job.run); }
  downloads(v.job.run, v.job.files);
  listRuns();
  return v;
}

// ---- past runs ---------------------------------------------------------------------------
async function listRuns() {
  const r = await get("/api/ema/runs"); if (!r) return r;
  const ul = $("ema-runs"); ul.innerHTML = "";
  for (const run of r.runs) {
    const li = document.createElement("li");
    // a run stopped before its survey was done holds no FRFs: listed, not openable
    const b = document.createElement(run.openable ? "a" : "span"); b.textContent = run.name; b.className = "ema-run";
    if (run.openable) { b.href = "#"; b.onclick = (ev) => { ev.preventDefault(); openRun(run.name); }; }
    li.appendChild(b); li.appendChild(document.createTextNode(run.running ? " (running)" : ` ${run.files.join(", ")}${run.openable ? "" : " (no FRFs: stopped before its survey was done)"}`));
    ul.appendChild(li);
  }
  return r;
}
async function openRun(name, extra) {
  const r = await post("/api/ema/open", { run: name, ...(extra || {}) });
  if (!r.ok) return r;
  E.opened = name; E.live = null;
  if (r.geometry) setStructure({ name: r.structure, sensors: r.sensors, geometry: r.geometry });
  showResult(r, null, name);
  $("ema-opened").textContent = `${name}: ${r.modes.length} modes in ${r.range_hz[0]}–${r.range_hz[1]} Hz (recorded ${r.recorded_range_hz[0]}–${r.recorded_range_hz[1]} Hz)`;
  if ($("ema-re-lo").value === "") { $("ema-re-lo").value = r.range_hz[0]; $("ema-re-hi").value = r.range_hz[1]; }
  downloads(name, r.files);
  return r;
}

// ---- wiring ------------------------------------------------------------------------------
function setView(v) {
  E.view = v; sessionStorage.setItem("hm_view", v);
  $("view-controller").classList.toggle("hidden", v !== "controller"); $("view-ema").classList.toggle("hidden", v !== "ema");
  $("view-btn-controller").classList.toggle("active", v === "controller"); $("view-btn-ema").classList.toggle("active", v === "ema");
  if (v === "ema") setTimeout(drawAll, 0);
}
async function init() {
  $("view-btn-controller").onclick = () => setView("controller");
  $("view-btn-ema").onclick = () => setView("ema");
  const st = await get("/api/ema/structures");
  if (!st || !st.bundled) { $("view-btn-ema").classList.add("hidden"); return; }  // no EMA desk (a hardware rig)
  for (const n of st.bundled) { const o = document.createElement("option"); o.value = n; o.textContent = n; $("ema-bundled").appendChild(o); }
  $("ema-bundled").onchange = () => chooseStructure({ name: $("ema-bundled").value });
  $("ema-file").onchange = async () => { const f = $("ema-file").files[0]; if (!f) return; chooseStructure({ name: f.name, text: await f.text() }); };
  $("ema-preflight").onclick = async () => {
    const r = await post("/api/ema/preflight", testRequest());
    const ul = $("ema-problems"); ul.innerHTML = "";
    if (!r.ok) { $("ema-plan").textContent = "refused: " + r.error; return; }
    const p = r.plan, k = p.peaks;
    $("ema-plan").textContent = `${p.lines} lines, period ${p.period_s} s; rig time at most ${p.most_s.toFixed(0)} s (budget ${p.budget_s} s, it needs ${p.least_s.toFixed(0)} s); ` +
      `peaks ${k.displacement_mm.toFixed(1)} / ${k.stroke_mm.toFixed(0)} mm, ${k.velocity_mm_s.toFixed(0)} / ${k.critical_speed_mm_s.toFixed(0)} mm/s, ${k.acceleration_m_s2.toFixed(2)} / ${k.max_acceleration_m_s2.toFixed(2)} m/s²; ` + p.stages.join("; ");
    $("ema-plan").className = "preflight-ok";
    for (const q of r.problems) { const li = document.createElement("li"); li.textContent = q; ul.appendChild(li); }
    setStructure(r.structure);
  };
  $("ema-start").onclick = async () => {
    const r = await post("/api/ema/start", testRequest());
    if (r.ok) { E.result = null; E.opened = null; E.live = null; E.mode = -1; showJob(r); drawAll(); }
  };
  $("ema-abort").onclick = () => post("/api/ema/abort", {});
  $("ema-mode-select").onchange = () => selectMode(Number($("ema-mode-select").value));
  $("ema-view").onchange = () => {};
  $("ema-reidentify").onclick = () => { if (E.opened || (E.job && E.job.run)) openRun(E.opened || E.job.run, { f_lo_hz: $("ema-re-lo").value, f_hi_hz: $("ema-re-hi").value, max_modes: $("ema-re-max").value }); };
  window.addEventListener("resize", drawAll);
  await chooseStructure({ name: st.bundled.includes("footbridge") ? "footbridge" : st.bundled[0] });
  const v = await loadJob();
  const runs = await listRuns();
  if ((!v || !v.job) && runs && runs.initial_run) { setView("ema"); await openRun(runs.initial_run); }
  setInterval(() => { if (E.view === "ema" || (E.job && (E.job.state === "running" || E.job.state === "starting"))) poll(); }, 500);
  E.ready = true;
}
setView(sessionStorage.getItem("hm_view") || "controller");
requestAnimationFrame(animate);
init();
})();
