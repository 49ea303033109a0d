// The BEAC console: one session's machine over its websocket (docs/protocol.md).
// No build step and nothing from a CDN: plotly.js comes from /vendor/plotly.min.js.

const XY_POINTS = 8000;       // ink on the plotter before the oldest is recycled
const REC_POINTS = 5000;      // samples per recorder channel kept
const FRAME_HEADER = 36;

const $ = (sel) => document.querySelector(sel);
const ui = {
  patch: $("#patch"), figure: $("#figure"), description: $("#description"),
  conn: $("#conn"), role: $("#role"), share: $("#share"), speed: $("#speed"),
  tComputer: $("#t-computer"), tReal: $("#t-real"), lag: $("#lag"), halted: $("#halted"),
  xyX: $("#xy-x"), xyY: $("#xy-y"), pen: $("#pen"), clearXY: $("#clear-xy"),
  recChannels: $("#rec-channels"), tdiv: $("#tdiv"),
  relayLamps: $("#relay-lamps"), overloadLamps: $("#overload-lamps"),
  meterAmp: $("#meter-amp"), meter: $("#meter"), pots: $("#pots"), params: $("#params"),
  errors: $("#errors"), toast: $("#toast"), large: $("#large"),
  report: $("#report"), reportLink: $("#report-link"), reportPdf: $("#report-pdf"),
};

const st = {
  session: null, token: null, viewer: null, ws: null, hello: null, controller: false,
  nextId: 1, pending: new Map(), retry: 0, closedByUs: false,
  penDown: true, recorder: [], lastT: 0, dirty: false, relayTimes: [],
  xyNew: { x: [], y: [] }, recNew: null, frames: 0, gaps: 0, acks: [], errors: [],
};
window.beacConsole = st;   // for tests and the curious: the console's live state

function toast(text) {
  ui.toast.textContent = text;
  ui.toast.hidden = false;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => { ui.toast.hidden = true; }, 4000);
}

// -- sessions ------------------------------------------------------------------
function readHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  return { session: h.get("session"), token: h.get("token"), viewer: h.get("viewer") };
}

async function newSession(patch) {
  const r = await fetch("/api/sessions", {
    method: "POST", headers: { "content-type": "application/json" },
    body: JSON.stringify({ patch }),
  });
  if (!r.ok) throw new Error((await r.json()).detail ?? r.statusText);
  const s = await r.json();
  location.hash = `session=${s.id}&token=${s.token}&viewer=${s.viewer}`;
  return s;
}

function shareLink() {
  const url = new URL(location.href);
  // the viewer id names the same machine but can never control it
  url.hash = `session=${st.viewer ?? st.session}`;
  ui.share.href = url.toString();
  ui.share.textContent = url.toString();
}

// -- websocket -------------------------------------------------------------------
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const q = st.token ? `?token=${encodeURIComponent(st.token)}` : "";
  const ws = new WebSocket(`${proto}://${location.host}/ws/sessions/${st.session}${q}`);
  ws.binaryType = "arraybuffer";
  st.ws = ws;
  setConn("connecting…", "");
  ws.onopen = () => { st.retry = 0; setConn("connected", "ok"); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") onMessage(JSON.parse(ev.data));
    else onFrame(ev.data);
  };
  ws.onclose = (ev) => {
    if (st.closedByUs) return;
    if (ev.code === 4404) { setConn("session gone", "bad"); startFresh(); return; }
    const wait = Math.min(5000, 300 * 2 ** st.retry++);
    setConn(`reconnecting in ${(wait / 1000).toFixed(1)} s`, "bad");
    setTimeout(connect, wait);
  };
}

function setConn(text, cls) {
  ui.conn.textContent = text;
  ui.conn.className = `badge ${cls}`;
}

function send(msg) {
  if (!st.ws || st.ws.readyState !== WebSocket.OPEN) { toast("not connected"); return null; }
  const id = st.nextId++;
  st.ws.send(JSON.stringify({ ...msg, id }));
  return id;
}

function onMessage(m) {
  switch (m.type) {
    case "hello": onHello(m); break;
    case "state": onState(m); break;
    case "events": onEvents(m.events); break;
    case "ack": onAck(m); break;
    case "error": onError(m); break;
    case "gap": st.gaps += 1; break;
    default: break;
  }
}

// -- hello: build the panels for this patch --------------------------------------
function onHello(h) {
  const samePatch = st.hello && st.hello.patch.id === h.patch.id;
  st.hello = h;
  st.controller = h.role === "controller";
  if (h.viewer) st.viewer = h.viewer;     // the controller learns its viewer link
  document.body.classList.toggle("viewer", !st.controller);
  ui.role.textContent = st.controller ? "controller" : "viewer (read-only)";
  for (const el of document.querySelectorAll("#live-controls, #pots, #params, #errors")) {
    el.disabled = !st.controller;
  }
  ui.patch.disabled = !st.controller;
  ui.patch.value = h.patch.id;
  ui.figure.textContent = h.patch.figure ? `Fig. ${h.patch.figure}` : "";
  ui.description.textContent = h.patch.description;
  ui.speed.value = h.speed === "max" ? "max" : (h.speed === 1 ? "beac" : "real");
  buildChannels(h, samePatch);
  buildPots(h.pots);
  buildParams(h.parameters);
  buildErrors(h.hardware_errors);
  buildLamps(h);
  shareLink();
}

// Channels are drawn in volts of the physical quantity's own sign: A1 carries −P_E, and the
// plotter shows +P_E in volts, labelled with what a volt means.
function sign(c) { return c.per_volt < 0 ? -1 : 1; }

function channelLabel(c) {
  const per = Math.abs(c.per_volt);
  const unit = c.unit === "V" ? "" : ` (1 V = ${+per.toPrecision(4)} ${c.unit})`;
  return `${c.label} [V]${unit}`;
}

function fillSelect(sel, items, value) {
  sel.replaceChildren(...items.map(([v, text]) => new Option(text, v)));
  if (value !== undefined) sel.value = value;
}

function buildChannels(h, keepTraces) {
  const names = h.channels.map((c) => [c.name, c.label || c.name]);
  const xy = h.plot?.xy ?? [h.channels[0]?.name, h.channels[1]?.name];
  fillSelect(ui.xyX, names, xy[0]);
  fillSelect(ui.xyY, names, xy[1]);
  const rec = h.plot?.recorder ?? h.channels.slice(0, 3).map((c) => c.name);
  ui.recChannels.replaceChildren(...h.channels.map((c) => {
    const lab = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.value = c.name;
    box.checked = rec.includes(c.name);
    box.addEventListener("change", () => resetRecorder());
    lab.append(box, ` ${c.label || c.name}`);
    return lab;
  }));
  if (!keepTraces) {
    clearXY();
    resetRecorder();
  }
}

function channelIndex(name) {
  return st.hello.channels.findIndex((c) => c.name === name);
}

// -- plots -------------------------------------------------------------------------
const plotCfg = { displaylogo: false, responsive: true, modeBarButtonsToRemove: ["lasso2d", "select2d"] };

function clearXY() {
  const h = st.hello;
  const cx = h.channels[channelIndex(ui.xyX.value)];
  const cy = h.channels[channelIndex(ui.xyY.value)];
  st.xyNew = { x: [], y: [] };
  const traces = [{ x: [], y: [], type: "scatter", mode: "lines", name: "pen",
                    line: { color: "#1f3b99", width: 2 } }];
  const check = h.check_curve;
  if (check) {
    traces.push({ x: check.x, y: check.y, type: "scatter", mode: "markers", name: check.label,
                  marker: { color: "#b04a00", size: 7, symbol: "circle-open" } });
  }
  Plotly.react("xy", traces, {
    margin: { l: 70, r: 20, t: 10, b: 60 }, paper_bgcolor: "#fffdf7", plot_bgcolor: "#fffdf7",
    xaxis: { title: { text: cx ? channelLabel(cx) : "" }, zeroline: true },
    yaxis: { title: { text: cy ? channelLabel(cy) : "" }, zeroline: true },
    showlegend: !!check, legend: { x: 0.55, y: 0.95 },
    font: { size: document.body.classList.contains("large") ? 20 : 13 },
  }, plotCfg);
}

function recorderChannels() {
  return [...ui.recChannels.querySelectorAll("input:checked")].map((b) => b.value);
}

function resetRecorder() {
  const chans = recorderChannels();
  st.recorder = chans;
  st.recNew = chans.map(() => ({ x: [], y: [] }));
  const traces = chans.map((name) => {
    const c = st.hello.channels[channelIndex(name)];
    return { x: [], y: [], type: "scatter", mode: "lines", name: channelLabel(c) };
  });
  st.recTraces = traces;
  st.recLayout = {
    margin: { l: 60, r: 20, t: 10, b: 50 }, paper_bgcolor: "#fffdf7", plot_bgcolor: "#fffdf7",
    xaxis: { title: { text: "computer time [s]" } }, yaxis: { title: { text: "volts" } },
    legend: { orientation: "h", y: -0.25 }, shapes: [], datarevision: 0,
    font: { size: document.body.classList.contains("large") ? 20 : 13 },
  };
  Plotly.react("recorder", traces, st.recLayout, plotCfg);
}

// The recorder keeps its own bounded arrays and redraws once per update (new data,
// the scrolled window and the relay marks in one Plotly.react).
function drawRecorder() {
  const span = 10 * Number(ui.tdiv.value);
  const r0 = st.recNew[0].x;
  const dt = r0.length > 1 ? (r0[r0.length - 1] - r0[0]) / (r0.length - 1) : 0.01;
  const keep = Math.min(REC_POINTS, Math.ceil(1.2 * span / Math.max(dt, 1e-9)) + 2);
  st.recTraces = st.recTraces.map((tr, k) => {
    const x = tr.x.concat(st.recNew[k].x);
    const y = tr.y.concat(st.recNew[k].y);
    const cut = Math.max(0, x.length - keep);
    return { ...tr, x: cut ? x.slice(cut) : x, y: cut ? y.slice(cut) : y };
  });
  st.recNew = st.recNew.map(() => ({ x: [], y: [] }));
  const t1 = Math.max(st.lastT, span);
  // relay switchings: one trace of vertical strokes across the pens (cheaper than shapes)
  let lo = Infinity;
  let hi = -Infinity;
  for (const tr of st.recTraces) for (const v of tr.y) { if (v < lo) lo = v; if (v > hi) hi = v; }
  const mx = [];
  const my = [];
  if (Number.isFinite(lo)) {
    for (const t of st.relayTimes.filter((x) => x > t1 - span).slice(-40)) {
      mx.push(t, t, null);
      my.push(lo, hi, null);
    }
  }
  const marks = { x: mx, y: my, type: "scatter", mode: "lines", name: "relay switchings",
                  hoverinfo: "skip", line: { color: "rgba(217,164,0,0.7)", width: 1 } };
  st.recLayout = { ...st.recLayout, xaxis: { ...st.recLayout.xaxis, range: [t1 - span, t1] },
                   datarevision: st.recLayout.datarevision + 1 };
  Plotly.react("recorder", [...st.recTraces, marks], st.recLayout, plotCfg);
}

// -- exports: the paper as it is, drawn by the server's renderer ---------------------------
function seriesOf(c, volts) {
  return { name: c.name, label: c.label, unit: c.unit, per_volt: Math.abs(c.per_volt) || 1,
           volts: Array.from(volts, (v) => (Number.isFinite(v) ? v : null)) };
}

function exportBody(which) {
  const h = st.hello;
  const gd = document.getElementById(which);
  if (which === "xy") {
    const ink = gd.data[0];
    const cx = h.channels[channelIndex(ui.xyX.value)];
    const cy = h.channels[channelIndex(ui.xyY.value)];
    return { kind: "xy", title: `${h.patch.title}: ${cy.label} against ${cx.label}`,
             x: seriesOf(cx, ink.x), y: seriesOf(cy, ink.y) };
  }
  const chans = st.recorder.map((name) => h.channels[channelIndex(name)]);
  const t = gd.data[0]?.x ?? [];
  const t0 = t.length ? t[0] : 0;
  return { kind: "recorder", title: `${h.patch.title}: time recorder`, t: Array.from(t),
           channels: chans.map((c, k) => seriesOf(c, gd.data[k].y)),
           marks: st.relayTimes.filter((x) => x >= t0) };
}

async function exportPlot(which, fmt) {
  if (!st.hello) return;
  const body = exportBody(which);
  const n = body.kind === "xy" ? body.x.volts.length : body.t.length;
  if (n < 2) { toast("nothing on the paper yet: OPERATE first"); return; }
  const r = await fetch(`/api/render/${fmt}`, {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  });
  if (!r.ok) { toast(`export failed: ${await errorText(r)}`); return; }
  const url = URL.createObjectURL(await r.blob());
  const a = document.createElement("a");
  a.href = url;
  a.download = `${st.hello.patch.id}-${which}.${fmt}`;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  st.exports = (st.exports ?? 0) + 1;
}

async function errorText(r) {
  try {
    const j = await r.json();
    return typeof j.detail === "string" ? j.detail : j.detail.map((d) => d.msg).join("; ");
  } catch { return `HTTP ${r.status}`; }
}

async function makeReport() {
  ui.report.disabled = true;
  ui.reportLink.hidden = true;
  ui.reportPdf.hidden = true;
  try {
    const r = await fetch(`/api/sessions/${st.session}/report`,
      { method: "POST", headers: { "X-Session-Token": st.token ?? "" } });
    if (!r.ok) { toast(`report: ${await errorText(r)}`); return; }
    let job = await r.json();
    toast("report: running the patch from RESET with these settings…");
    while (job.status === "queued" || job.status === "running") {
      job = await (await fetch(`/api/runs/${job.id}?wait=20`)).json();
    }
    if (job.status !== "done") { toast(`report: the run ${job.status}: ${job.error ?? ""}`); return; }
    ui.reportLink.href = job.links.report_html;
    ui.reportPdf.href = job.links.report_pdf;
    ui.reportLink.hidden = false;
    ui.reportPdf.hidden = false;
    toast("report ready");
  } finally {
    ui.report.disabled = false;
  }
}

function onFrame(buf) {
  const dv = new DataView(buf);
  const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
  if (magic !== "BEAC" || dv.getUint8(5) !== 1) return;
  const flags = dv.getUint16(6, true);
  st.seq = dv.getUint32(8, true);
  const n = dv.getUint32(12, true);
  const c = dv.getUint32(16, true);
  const t0 = dv.getFloat64(20, true);
  const dt = dv.getFloat64(28, true);
  const vals = new Float32Array(buf, FRAME_HEADER, n * c);
  if (flags & 2) {
    const at = FRAME_HEADER + 4 * n * c;
    const len = dv.getUint32(at, true);
    const text = new TextDecoder().decode(new Uint8Array(buf, at + 4, len));
    onEvents(JSON.parse(text));
  }
  st.frames += 1;
  const ix = channelIndex(ui.xyX.value);
  const iy = channelIndex(ui.xyY.value);
  const chans = st.hello.channels;
  if (st.penDown && ix >= 0 && iy >= 0) {
    const sx = sign(chans[ix]);
    const sy = sign(chans[iy]);
    for (let i = 0; i < n; i++) {
      st.xyNew.x.push(sx * vals[i * c + ix]);
      st.xyNew.y.push(sy * vals[i * c + iy]);
    }
  }
  st.recorder.forEach((name, k) => {
    const j = channelIndex(name);
    const sj = sign(chans[j]);
    const dst = st.recNew[k];
    for (let i = 0; i < n; i++) {
      dst.x.push(t0 + i * dt);
      dst.y.push(sj * vals[i * c + j]);
    }
  });
  st.lastT = t0 + (n - 1) * dt;
  st.dirty = true;
}

// One plot is redrawn per animation frame, in turn, so that a frame stays short; the pen
// at most 20 times a second and the strip chart 10 times (each redraw costs 15–30 ms).
let turn = 0;
const MIN_GAP_MS = { xy: 50, recorder: 100 };
const lastDrawn = { xy: 0, recorder: 0 };

function draw() {
  if (st.dirty && st.hello) {
    // tell the server what has been drawn: at max speed it waits for slow pages
    if (st.ws && st.ws.readyState === WebSocket.OPEN) {
      st.ws.send(JSON.stringify({ type: "seen", seq: st.seq }));
    }
    turn ^= 1;
    const now = performance.now();
    const xyDue = st.xyNew.x.length && now - lastDrawn.xy >= MIN_GAP_MS.xy;
    const recDue = st.recNew && st.recNew.some((r) => r.x.length)
      && now - lastDrawn.recorder >= MIN_GAP_MS.recorder;
    if (xyDue && (turn === 0 || !recDue)) {
      Plotly.extendTraces("xy", { x: [st.xyNew.x], y: [st.xyNew.y] }, [0], XY_POINTS);
      st.xyNew = { x: [], y: [] };
      lastDrawn.xy = now;
    } else if (recDue) {
      drawRecorder();
      lastDrawn.recorder = now;
    }
    st.dirty = st.xyNew.x.length > 0 || (st.recNew && st.recNew.some((r) => r.x.length));
  }
  requestAnimationFrame(draw);
}

// -- state and events ------------------------------------------------------------------
function onState(s) {
  ui.tComputer.textContent = s.t_computer.toFixed(3);
  ui.tReal.textContent = s.t_real.toFixed(4);
  ui.lag.textContent = s.lag_s.toFixed(3);
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.classList.toggle("active", b.dataset.mode === s.mode);
    b.setAttribute("aria-pressed", String(b.dataset.mode === s.mode));
  }
  for (const [rid, on] of Object.entries(s.relays)) setLamp(`relay-${rid}`, on);
  for (const lamp of ui.overloadLamps.children) {
    const amp = lamp.dataset.amp;
    const t = s.lamps[amp];
    lamp.classList.toggle("on", t !== undefined);
    lamp.title = t !== undefined ? `${amp}: overloaded at t = ${t.toFixed(4)} s` : `${amp}: in range`;
  }
  const v = s.volts?.[ui.meterAmp.value];
  ui.meter.textContent = v === undefined ? "—" : v.toFixed(3);
  ui.halted.hidden = !s.halted;
  ui.halted.textContent = s.halted ? `halted: ${s.halted}` : "";
}

function onEvents(events) {
  for (const e of events) {
    if (e.kind === "relay") {
      st.relayTimes.push(e.t);
      setLamp(`relay-${e.element}`, e.value === 1);
    } else if (e.kind === "overload") {
      const lamp = ui.overloadLamps.querySelector(`[data-amp="${e.element}"]`);
      if (lamp) {
        lamp.classList.add("on");
        lamp.title = `${e.element}: overloaded at t = ${e.t.toFixed(4)} s`;
      }
    }
  }
  if (st.relayTimes.length > 5000) st.relayTimes.splice(0, st.relayTimes.length - 5000);
}

function setLamp(id, on) {
  const el = document.getElementById(id);
  if (el) {
    el.classList.toggle("on", !!on);
    el.setAttribute("aria-label", `${el.textContent} ${on ? "energized" : "released"}`);
  }
}

function buildLamps(h) {
  ui.relayLamps.replaceChildren(...h.relays.map((r) => {
    const s = document.createElement("span");
    s.className = "lamp relay";
    s.id = `relay-${r}`;
    s.textContent = r;
    return s;
  }));
  ui.overloadLamps.replaceChildren(...h.amplifiers.map((a) => {
    const s = document.createElement("span");
    s.className = "lamp overload";
    s.dataset.amp = a;
    s.textContent = a;
    s.title = `${a}: in range`;
    return s;
  }));
  fillSelect(ui.meterAmp, h.amplifiers.map((a) => [a, a]), ui.meterAmp.value || h.amplifiers[0]);
}

// -- controls ----------------------------------------------------------------------------
function onAck(m) {
  st.acks.push(m);
  const el = st.pending.get(m.id);
  if (el) {
    el.classList.remove("pending");
    el.classList.add("acked");
    el.title = `applies from t = ${m.applies_from.toFixed(4)} s`;
    st.pending.delete(m.id);
  }
}

function onError(m) {
  st.errors.push(m);
  const el = st.pending.get(m.id);
  if (el) {
    el.classList.remove("pending");
    st.pending.delete(m.id);
  }
  toast(m.field ? `${m.field}: ${m.message}` : m.message);
}

function setValues(values, statusEl) {
  const id = send({ type: "set", values });
  if (id !== null && statusEl) {
    statusEl.classList.remove("acked");
    statusEl.classList.add("pending");
    st.pending.set(id, statusEl);
  }
}

function buildPots(pots) {
  ui.pots.replaceChildren(...pots.map((p) => {
    const row = document.createElement("div");
    row.className = "knob";
    const name = document.createElement("label");
    name.className = "name";
    name.textContent = p.name;
    const dial = document.createElement("input");
    dial.type = "range";
    dial.min = "0"; dial.max = "1"; dial.step = "0.001";
    dial.value = String(p.setting);
    dial.id = `pot-${p.name.replace(".", "_")}`;
    dial.setAttribute("aria-label", `pot ${p.name}`);
    name.htmlFor = dial.id;
    const num = document.createElement("input");
    num.type = "number";
    num.min = "0"; num.max = "1"; num.step = "0.001";
    num.value = p.setting.toFixed(3);
    num.setAttribute("aria-label", `pot ${p.name} setting`);
    const status = document.createElement("span");
    status.className = "status";
    const meaning = document.createElement("span");
    meaning.className = "meaning";
    meaning.textContent = p.meaning;
    const commit = (v) => {
      const x = Math.min(1, Math.max(0, Number(v)));
      if (!Number.isFinite(x)) return;
      dial.value = String(x);
      num.value = x.toFixed(3);
      setValues({ [p.name]: x }, status);
    };
    dial.addEventListener("change", () => commit(dial.value));
    dial.addEventListener("keydown", (ev) => {
      if (!ev.shiftKey || !["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight"].includes(ev.key)) return;
      ev.preventDefault();       // shift + arrow: coarse steps of 0.01
      const up = ev.key === "ArrowUp" || ev.key === "ArrowRight";
      commit(Number(dial.value) + (up ? 0.01 : -0.01));
    });
    dial.addEventListener("input", () => { num.value = Number(dial.value).toFixed(3); });
    dial.addEventListener("wheel", (ev) => {
      ev.preventDefault();
      commit(Number(dial.value) + (ev.deltaY < 0 ? 0.001 : -0.001) * (ev.shiftKey ? 10 : 1));
    }, { passive: false });
    num.addEventListener("change", () => commit(num.value));
    row.append(name, dial, num, status, meaning);
    return row;
  }));
}

function buildParams(params) {
  ui.params.replaceChildren(...params.map((p) => {
    const row = document.createElement("label");
    row.className = "param";
    const name = document.createElement("span");
    name.textContent = p.name;
    const input = document.createElement("input");
    input.value = p.value;
    input.setAttribute("aria-label", `parameter ${p.name} with units`);
    const status = document.createElement("span");
    status.className = "status";
    input.addEventListener("change", () => setValues({ [p.name]: input.value }, status));
    const meaning = document.createElement("span");
    meaning.className = "meaning";
    meaning.textContent = p.meaning;
    row.append(name, input, meaning);
    return row;
  }));
}

function buildErrors(errors) {
  ui.errors.replaceChildren(...Object.entries(errors).map(([eid, fields]) => {
    const row = document.createElement("label");
    const box = document.createElement("input");
    box.type = "checkbox";
    box.checked = Object.values(fields).some((v) => v !== 0);
    box.setAttribute("aria-label", `hardware errors of ${eid}`);
    box.addEventListener("change", () => setValues({ [`${eid}.errors`]: box.checked ? "on" : "off" }));
    const shown = Object.entries(fields).filter(([, v]) => v !== 0).map(([k, v]) => `${k}=${v}`);
    row.append(box, ` ${eid}`, Object.assign(document.createElement("span"),
      { className: "muted", textContent: shown.length ? ` (${shown.join(", ")})` : "" }));
    return row;
  }));
}

// -- wiring ---------------------------------------------------------------------------------
for (const b of document.querySelectorAll("[data-mode]")) {
  b.addEventListener("click", () => {
    send({ type: "mode", mode: b.dataset.mode });
    if (b.dataset.mode === "RESET") {
      for (const lamp of ui.overloadLamps.children) lamp.classList.remove("on");
    }
  });
}
ui.speed.addEventListener("change", () => send({ type: "speed", speed: ui.speed.value }));
ui.pen.addEventListener("click", () => {
  st.penDown = !st.penDown;
  ui.pen.textContent = st.penDown ? "pen up" : "pen down";
  ui.pen.setAttribute("aria-pressed", String(!st.penDown));
});
ui.clearXY.addEventListener("click", clearXY);
for (const b of document.querySelectorAll("[data-plot]")) {
  b.addEventListener("click", () => exportPlot(b.dataset.plot, b.dataset.fmt));
}
ui.report.addEventListener("click", makeReport);
ui.xyX.addEventListener("change", clearXY);
ui.xyY.addEventListener("change", clearXY);
ui.tdiv.addEventListener("change", () => { st.dirty = true; });
ui.large.addEventListener("click", () => {
  const on = document.body.classList.toggle("large");
  ui.large.setAttribute("aria-pressed", String(on));
  clearXY();
  resetRecorder();
});
ui.patch.addEventListener("change", () => {
  send({ type: "patch", patch: ui.patch.value });
  st.relayTimes = [];
});

async function loadPatches() {
  const patches = await (await fetch("/api/patches")).json();
  const groups = new Map();
  for (const p of patches) {
    if (!groups.has(p.group)) groups.set(p.group, []);
    groups.get(p.group).push(p);
  }
  ui.patch.replaceChildren(...[...groups].map(([g, ps]) => {
    const og = document.createElement("optgroup");
    og.label = g;
    og.append(...ps.map((p) => {
      const o = new Option(`${p.figure ? `Fig. ${p.figure} — ` : ""}${p.title}`, p.id);
      o.title = p.description;
      return o;
    }));
    return og;
  }));
  return patches;
}

async function startFresh() {
  const s = await newSession(new URLSearchParams(location.search).get("patch") || "pescara");
  st.session = s.id;
  st.token = s.token;
  st.viewer = s.viewer;
  connect();
}

async function main() {
  await loadPatches();
  const h = readHash();
  if (h.session) {
    st.session = h.session;
    st.token = h.token;
    st.viewer = h.viewer;
    connect();
  } else {
    await startFresh();
  }
  requestAnimationFrame(draw);
}

main().catch((err) => toast(`could not start the console: ${err.message ?? err}`));
