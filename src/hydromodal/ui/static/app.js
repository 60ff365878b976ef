// hydromodal front panel (Appendix A-VI): stream, charts, commands.  No build step.
"use strict";
const $ = (id) => document.getElementById(id);
// the access token, if any, is a cookie the server set (it left the address bar)
// the client id lives in the tab's session storage: a reload keeps control (and does not
// abort a running modal analysis); another tab or browser is another client.  A duplicated
// tab inherits the session storage: the tabs ask each other on a BroadcastChannel and the
// newcomer takes a fresh id (otherwise both would share control).
const newId = () => (crypto.randomUUID ? crypto.randomUUID() : String(Math.random()).slice(2));
let CLIENT = sessionStorage.getItem("hm_client") || newId();
sessionStorage.setItem("hm_client", CLIENT);
const tabs = ("BroadcastChannel" in window) ? new BroadcastChannel("hydromodal-tabs") : null;
let idChecked = !tabs;
if (tabs) {
  tabs.onmessage = (ev) => {
    const m = ev.data || {};
    if (m.who === CLIENT && idChecked) tabs.postMessage({ mine: CLIENT });
    if (m.mine === CLIENT && !idChecked) {
      CLIENT = newId(); sessionStorage.setItem("hm_client", CLIENT); window.hm.client = CLIENT;
    }
  };
  tabs.postMessage({ who: CLIENT });
  setTimeout(() => { idChecked = true; }, 250);
}
const STALE_MS = 1000;  // no stream message this long: shown as disconnected
let connected = false, lastMsg = 0;
const WINDOW_S = 5;
const MAXPTS = 12000;
const data = { t: [], ref: [], fb: [], err: [], u: [], i: [] };
let status = null, kw = 48.54, units = "mm", lastWall = 0, latencies = [];
window.hm = { latencyMs: null, samples: 0, status: null, client: CLIENT, data, connected: false };

function show(msg, ok) {
  const el = $("message");
  el.textContent = msg || "";
  el.style.color = ok ? "#116b2f" : "#b00020";
}

async function send(msg) {
  let r;
  try {
    // the E-stop has its own route: nothing parsed, no queue in front of it
    r = await fetch(msg.cmd === "estop" ? "/api/estop" : "/api/command", {
      method: "POST", headers: { "Content-Type": "application/json", "X-Client": CLIENT },
      body: JSON.stringify(msg),
    });
  } catch (e) {
    setConnected(false);
    show(msg.cmd === "estop" ? "E-STOP NOT DELIVERED: no connection to the controller — use the hardware E-stop"
      : "not sent: no connection to the controller");
    return { ok: false, error: "no connection" };
  }
  let body = {};
  try { body = await r.json(); } catch (e) { body = { ok: false, error: "bad reply" }; }
  if (!body.ok) show("refused: " + body.error); else show("");
  return body;
}

function setConnected(on) {
  if (on === connected) return;
  connected = on; window.hm.connected = on;
  document.body.classList.toggle("disconnected", !on);
  $("disconnected").classList.toggle("hidden", on);
  // marked unavailable, but still tried: a stale stream is not proof the server is gone
  $("estop").classList.toggle("unavailable", !on);
  $("estop").title = on ? "Emergency stop (Esc)" : "unavailable: no connection — use the hardware E-stop";
}
setInterval(() => { if (connected && Date.now() - lastMsg > STALE_MS) setConnected(false); }, 200);

// ---- stream ------------------------------------------------------------------------
function connect() {
  if (!idChecked) { setTimeout(connect, 50); return; }
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}/ws?client=${CLIENT}`);
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    lastMsg = Date.now(); setConnected(true);
    // the heartbeat: control lives only while this page draws the stream it is sent
    if (msg.n) ws.send(JSON.stringify({ ack: msg.n }));
    msg.status.you_control = msg.you_control;
    msg.status.fifo_remaining = msg.remaining; msg.status.fifo_lost = msg.lost;
    for (const s of msg.samples) {
      const [wall, t, ref, fb, err, u, i] = s;
      data.t.push(t); data.ref.push(ref); data.fb.push(fb); data.err.push(err); data.u.push(u); data.i.push(i);
      lastWall = wall;
    }
    window.hm.samples += msg.samples.length;
    for (const k in data) if (data[k].length > MAXPTS) data[k].splice(0, data[k].length - MAXPTS);
    if (msg.events.length) addEvents(msg.events);
    update(msg.status);
  };
  ws.onclose = () => { setConnected(false); setTimeout(connect, 500); };
}

function addEvents(evs) {
  const ul = $("events");
  for (const e of evs) {
    const li = document.createElement("li");
    li.textContent = `${e.time_s.toFixed(3)} s  ${e.kind}: ${e.message}`;
    if (e.trip) li.className = "trip-ev";
    ul.prepend(li);
  }
}

function led(id, on) { $(id).classList.toggle("on", !!on); }
function fmt(v, d) { return (v === null || v === undefined || Number.isNaN(v)) ? "—" : Number(v).toFixed(d); }

function update(st) {
  status = st; window.hm.status = st;
  const control = st.mode === "CONTROL";
  led("state-configure-led", !control); led("state-control-led", control);
  if (document.activeElement !== $("mode-control") && document.activeElement !== $("mode-configure")) {
    $("mode-control").checked = control; $("mode-configure").checked = !control;
  }
  led("manifold-led", st.manifold_on); led("modal-led", st.modal_led);
  led("units-mm-led", units === "mm"); led("units-v-led", units === "V");
  $("loop-cycle").textContent = fmt(st.loop_cycle_us, 2);
  $("stream-cycle").textContent = fmt(st.stream_cycle_ms, 1);
  $("fifo-remaining").textContent = st.fifo_remaining;
  $("fifo-warning").classList.toggle("hidden", !(st.fifo_lost || st.fifo_remaining > 0.8 * st.fifo_size));
  $("stream-measured").textContent = fmt(measuredRate(), 0);
  $("trip").textContent = (st.trip ? "TRIP: " + st.trip : "") + (st.loop_error ? "  (control-loop error: " + st.loop_error + ")" : "");
  $("control-owner").textContent = st.you_control ? "you have control" : (st.controlling ? "read-only (another client has control)" : "read-only");
  $("take-control").classList.toggle("hidden", !!st.you_control);
  $("command-value").textContent = fmt(st.command_v, 3);
  $("ref-value").textContent = fmtPos(st.reference_m); $("fb-value").textContent = fmtPos(st.feedback_m);
  $("rc-value").textContent = fmt(st.compensation_ratio, 4);
  for (const [id, on] of [["valve", st.valve_on], ["manifold", st.manifold_on], ["compensator", st.compensator_on]])
    if (document.activeElement !== $(id)) $(id).checked = !!on;
  if (document.activeElement !== $("analysis")) $("analysis").value = st.analysis;
  kw = st.config.kw_v_mm;
  $("rig-spc").textContent = fmt(st.critical_speed_mm_s, 0);
  $("n-modes").textContent = st.plan ? st.plan.n_modes : 0;
  const mp = st.modal_progress || {};
  $("cur-mode").textContent = mp.mode || 0; $("modal-freq").textContent = fmt(mp.frequency_hz, 2);
  $("modal-amp").textContent = fmt(mp.amplitude_mm, 3); $("modal-phase").textContent = mp.phase || "";
  $("rec-file").textContent = st.recording ? "recording to " + st.recording : "";
  if (st.recording !== lastRecording) { lastRecording = st.recording; listRecordings(); }
  if (st.plan && !planShown) { $("plan-summary").textContent = `${st.plan.name}: ${st.plan.n_modes} modes loaded`; planShown = true; }
  fillConfig(st.config);
  fillResults(st.results);
}

let configFilled = false, gainsFilled = false, planShown = false, lastRecording;
async function listRecordings() {
  let body;
  try { body = await (await fetch("/api/recordings")).json(); }
  catch (e) { return; }
  const ul = $("rec-list"); ul.innerHTML = "";
  for (const r of body.recordings || []) {
    const li = document.createElement("li");
    if (r.recording) { li.textContent = r.name + " (recording)"; }
    else {
      const a = document.createElement("a");
      a.href = "/api/recordings/" + encodeURIComponent(r.name);
      a.textContent = r.name; li.appendChild(a);
      li.appendChild(document.createTextNode(` ${(r.bytes / 1e6).toFixed(1)} MB`));
    }
    ul.appendChild(li);
  }
}
function fillConfig(c) {
  if (!configFilled) {
    const map = { "ao-min": c.ao_min_v, "ao-max": c.ao_max_v, "ai-min": c.ai_min_v, "ai-max": c.ai_max_v,
      "lvdt-min": c.lvdt_min_v, "lvdt-max": c.lvdt_max_v, stroke: c.stroke_mm, "max-accel": c.max_accel_g.toFixed(4) };
    for (const k in map) $(k).value = map[k];
    configFilled = true;
  }
  if (!gainsFilled) {
    const g = c.default_gains; $("kp").value = g.kp; $("ti").value = (g.ti_s === "inf" ? "inf" : g.ti_s); $("td").value = g.td_s;
    gainsFilled = true;
  }
}

function fillResults(rs) {
  const tb = $("results").querySelector("tbody");
  if (tb.children.length === rs.length) return;
  tb.innerHTML = "";
  for (const r of rs) {
    const tr = document.createElement("tr");
    for (const v of [r.mode, fmt(r.frequency_hz, 2), fmt(r.amplitude_mm, 3), fmt(r.achieved_amplitude_mm, 4),
      fmt(r.main_harmonic_error_pct, 5), fmt(r.static_error_pct, 5), fmt(r.thd_pct, 3), fmt(r.compensation_ratio, 4), r.status]) {
      const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
    }
    tb.appendChild(tr);
  }
}

function fmtPos(m) { return units === "mm" ? fmt(m * 1e3, 3) + " mm" : fmt(m * 1e3 * kw, 4) + " V"; }
function measuredRate() {
  const n = data.t.length; if (n < 20) return null;
  const span = data.t[n - 1] - data.t[Math.max(0, n - 400)];
  return span > 0 ? (Math.min(n, 400) - 1) / span : null;
}

// ---- charts ------------------------------------------------------------------------
function drawChart(canvas, series, tEnd) {
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== w * dpr) { canvas.width = w * dpr; canvas.height = h * dpr; }
  const g = canvas.getContext("2d"); g.setTransform(dpr, 0, 0, dpr, 0, 0); g.clearRect(0, 0, w, h);
  const t0 = tEnd - WINDOW_S; let lo = Infinity, hi = -Infinity;
  let start = data.t.findIndex((t) => t >= t0); if (start < 0) start = data.t.length;
  for (const s of series) for (let k = start; k < s.y.length; k++) { const v = s.y[k] * s.k; if (v < lo) lo = v; if (v > hi) hi = v; }
  if (!(hi > lo)) { lo = (isFinite(lo) ? lo : 0) - 1; hi = lo + 2; }
  const pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
  const L = 48, X = (t) => L + (w - L - 6) * (t - t0) / WINDOW_S, Y = (v) => h - 16 - (h - 22) * (v - lo) / (hi - lo);
  g.strokeStyle = "#e2e7ed"; g.fillStyle = "#5a6470"; g.font = "10px sans-serif"; g.lineWidth = 1;
  for (let j = 0; j <= 4; j++) { const v = lo + (hi - lo) * j / 4, y = Y(v); g.beginPath(); g.moveTo(L, y); g.lineTo(w, y); g.stroke(); g.fillText(v.toPrecision(3), 2, y + 3); }
  for (let j = 0; j <= WINDOW_S; j++) { const x = X(t0 + j); g.beginPath(); g.moveTo(x, 0); g.lineTo(x, h - 14); g.stroke(); g.fillText((t0 + j).toFixed(0) + " s", x - 8, h - 3); }
  series.forEach((s, n) => {
    g.strokeStyle = s.c; g.lineWidth = 1.5; g.beginPath();
    for (let k = start; k < s.y.length; k++) { const x = X(data.t[k]), y = Y(s.y[k] * s.k); k === start ? g.moveTo(x, y) : g.lineTo(x, y); }
    g.stroke(); g.fillStyle = s.c; g.fillText(s.name, L + 6 + 110 * n, 10);
  });
}

function frame() {
  const n = data.t.length;
  if (n) {
    const tEnd = Math.max(data.t[n - 1], WINDOW_S);
    const k = units === "mm" ? 1e3 : 1e3 * kw;
    if ($("show-ref").checked) drawChart($("chart-pos"), [{ y: data.ref, k, c: "#1f77b4", name: "reference" }, { y: data.fb, k, c: "#d62728", name: "feedback" }], tEnd);
    if ($("show-err").checked) drawChart($("chart-err"), [{ y: data.err, k, c: "#9467bd", name: "error" }], tEnd);
    if ($("show-cmd").checked) drawChart($("chart-cmd"), [{ y: data.u, k: 1, c: "#2ca02c", name: "U [V]" }, { y: data.i, k: 1e3, c: "#ff7f0e", name: "Vi [mA]" }], tEnd);
    const lat = Date.now() - lastWall * 1000;
    latencies.push(lat); if (latencies.length > 60) latencies.shift();
    window.hm.latencyMs = Math.max(...latencies);
    $("latency").textContent = lat.toFixed(0);
  }
  requestAnimationFrame(frame);
}

// ---- controls ----------------------------------------------------------------------
function num(id) { return $(id).value; }
function spcUpdate() {
  const f = parseFloat(num("freq")), a = parseFloat(num("amp"));
  $("spc").textContent = (isFinite(f) && isFinite(a)) ? (Math.sqrt(3) * 2 * Math.PI * f * Math.abs(a)).toFixed(1) : "—";
}
function wire() {
  $("estop").onclick = () => send({ cmd: "estop" });
  document.addEventListener("keydown", (e) => { if (e.key === "Escape") { e.preventDefault(); send({ cmd: "estop" }); } });
  $("take-control").onclick = () => send({ cmd: "take_control" });
  $("mode-control").onchange = () => send({ cmd: "mode", value: "control" });
  $("mode-configure").onchange = () => send({ cmd: "mode", value: "configure" });
  $("units").onchange = () => { units = $("units").value; document.querySelectorAll(".u").forEach((e) => e.textContent = units); };
  $("stream-rate-set").onclick = () => send({ cmd: "stream_rate", hz: num("stream-rate") });
  $("tab-configure").onclick = () => tab("configure"); $("tab-control").onclick = () => tab("control");
  // a refused switch flips back at once (the status update skips the focused element)
  for (const id of ["valve", "manifold", "compensator"]) $(id).onchange = async () => {
    const r = await send({ cmd: id, on: $(id).checked });
    if (!r.ok && status) $(id).checked = !!status[id + "_on"];
  };
  $("analysis").onchange = () => send({ cmd: "analysis", value: $("analysis").value });
  const signal = () => send({ cmd: "signal", kind: $("signal-type").value, amplitude_mm: num("amp"), offset_mm: num("offset"), frequency_hz: num("freq") });
  $("apply-signal").onclick = signal;
  $("start").onclick = async () => { const r = await signal(); if (r.ok) send({ cmd: "start" }); };
  $("stop").onclick = () => send({ cmd: "stop" });
  $("apply-gains").onclick = async () => {
    const g = { cmd: "gains", kp: num("kp"), ti_s: num("ti"), td_s: num("td") };
    const r = await send(g);
    // beyond the predicted ultimate gain: the operator may confirm explicitly
    if (!r.ok && (r.error || "").includes("confirm: true") &&
        window.confirm(r.error.replace(" (send confirm: true to apply them anyway)", "") + "\n\nApply these gains anyway?"))
      send({ ...g, confirm: true });
  };
  $("reset").onclick = () => send({ cmd: "reset" });
  $("modal-start").onclick = () => send({ cmd: "modal_start" });
  $("modal-abort").onclick = () => send({ cmd: "modal_abort" });
  $("apply-config").onclick = () => send({ cmd: "config", values: { ao_min_v: num("ao-min"), ao_max_v: num("ao-max"), ai_min_v: num("ai-min"),
    ai_max_v: num("ai-max"), lvdt_min_v: num("lvdt-min"), lvdt_max_v: num("lvdt-max"), stroke_mm: num("stroke"), max_accel_g: num("max-accel") } });
  for (const id of ["freq", "amp"]) $(id).oninput = spcUpdate;
  $("plan-file").onchange = async () => {
    const f = $("plan-file").files[0]; if (!f) return;
    const text = await f.text();
    const r = await send({ cmd: "plan", name: f.name, text });
    const ul = $("plan-errors"); ul.innerHTML = "";
    if (r.ok) { $("plan-summary").textContent = `${f.name}: ${r.modes.length} modes, all within the limits`; planShown = true; }
    else {
      $("plan-summary").textContent = `${f.name}: refused, nothing was loaded`;
      for (const p of (r.problems || [])) { const li = document.createElement("li"); li.textContent = `line ${p.line}: ${p.message}`; ul.appendChild(li); }
    }
  };
  $("rec-start").onclick = async () => { const r = await send({ cmd: "record_start", name: $("rec-name").value }); if (r.ok) $("rec-download").classList.add("hidden"); };
  $("rec-stop").onclick = async () => {
    const r = await send({ cmd: "record_stop" });
    if (r.ok) { const a = $("rec-download"); a.href = "/api/recordings/" + encodeURIComponent(r.file); a.textContent = "download " + r.file; a.classList.remove("hidden"); }
  };
  $("show-ref").onchange = () => $("box-pos").classList.toggle("hidden", !$("show-ref").checked);
  $("show-err").onchange = () => $("box-err").classList.toggle("hidden", !$("show-err").checked);
  $("show-cmd").onchange = () => $("box-cmd").classList.toggle("hidden", !$("show-cmd").checked);
  spcUpdate();
}
function tab(name) {
  for (const n of ["configure", "control"]) { $("pane-" + n).classList.toggle("hidden", n !== name); $("tab-" + n).classList.toggle("active", n === name); }
  sessionStorage.setItem("hm_tab", name);
}
wire(); tab(sessionStorage.getItem("hm_tab") || "configure"); setConnected(false); connect(); requestAnimationFrame(frame);
