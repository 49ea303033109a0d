// The time recorder: a strip chart with one strip per channel, each with its own axis in
// volts or in its physical unit, ten divisions of the chosen time/div across, and the
// relay switchings marked.  RESET starts a fresh strip.

import { $, append, channel, el, on, st } from "./state.js";
import { factor, shortTitle, sign } from "./units.js";
import { plotConfig, plotStyle } from "./layout.js";

export const REC_POINTS = 5000;     // samples per channel kept
const PER_PIXEL = 2;                // samples drawn per pixel column of the strip at most
const COLOURS = ["#1f3b99", "#b04a00", "#2e8b57", "#7a3fa0", "#c0392b", "#1b7f9e", "#6b5b00", "#444"];

const ui = {};
const strip = { names: [], t: [], v: [], newT: [], newV: [], physical: true, dirty: false, scales: {} };
st.strip = strip;

export function initRecorder() {
  Object.assign(ui, { plot: $("#recorder"), channels: $("#rec-channels"), tdiv: $("#tdiv"),
                      units: $("#rec-units") });
  ui.tdiv.addEventListener("change", () => { strip.dirty = true; });
  ui.units.addEventListener("change", () => {
    strip.physical = ui.units.value === "physical";
    strip.dirty = true;
  });
  on("hello", onHello);
  on("fresh-paper", () => restart(strip.names));
  on("samples", onSamples);
  on("events", (evs) => { if (evs.some((e) => e.kind === "relay")) strip.dirty = true; });
  on("layout", () => { strip.dirty = true; drawRecorder(); });
}

function onHello(h) {
  const rec = h.plot?.recorder ?? h.channels.slice(0, 3).map((c) => c.name);
  ui.channels.replaceChildren(...h.channels.map((c) => {
    const box = el("input", { type: "checkbox", value: c.name, checked: rec.includes(c.name) });
    box.addEventListener("change", () => restart(chosen()));
    return el("label", { className: "chip", title: `record ${c.label || c.name} on its own strip` },
              box, ` ${c.label || c.name}`);
  }));
  restart(chosen());
}

function chosen() {
  return [...ui.channels.querySelectorAll("input:checked")].map((b) => b.value);
}

function restart(names) {
  strip.names = names;
  st.recorder = names;
  strip.t = [];
  strip.v = names.map(() => []);
  strip.newT = [];
  strip.newV = names.map(() => []);
  strip.scales = {};
  strip.dirty = true;
  drawRecorder();
}

function onSamples({ t0, dt, n, c, vals }) {
  const idx = strip.names.map((name) => channel(name));
  for (let i = 0; i < n; i++) strip.newT.push(t0 + i * dt);
  idx.forEach((ch, k) => {
    const dst = strip.newV[k];
    const s = sign(ch);
    for (let i = 0; i < n; i++) dst.push(s * vals[i * c + ch.index]);
  });
  const extra = strip.newT.length - REC_POINTS;
  if (extra > 0) {
    strip.newT.splice(0, extra);
    strip.newV.forEach((a) => a.splice(0, extra));
  }
}

export function recorderDue() { return strip.newT.length > 0 || strip.dirty; }

function span() { return 10 * Number(ui.tdiv.value); }

/** New samples onto the strip's record and the window scrolled, without drawing: also
 * while another view is in the recorder's place, so the record stays whole and bounded. */
export function absorbRecorder() {
  append(strip.t, strip.newT);
  strip.newV.forEach((a, k) => append(strip.v[k], a));
  strip.newT = [];
  strip.newV = strip.names.map(() => []);
  const w = span();
  const t1 = strip.t.length ? strip.t[strip.t.length - 1] : 0;
  const tStart = Math.max(0, t1 - w);
  let cut = 0;
  const from = t1 - 1.2 * w;
  while (cut < strip.t.length && strip.t[cut] < from) cut++;
  cut = Math.max(cut, strip.t.length - REC_POINTS);
  if (cut > 0) {
    strip.t.splice(0, cut);
    strip.v.forEach((a) => a.splice(0, cut));
  }
  return { w, tStart, t1 };
}

/** New samples onto the strip, the window scrolled, and one Plotly.react. */
export function drawRecorder() {
  if (!st.hello) return;
  const s = plotStyle();
  const { w, tStart, t1 } = absorbRecorder();
  strip.dirty = false;

  // what is drawn: the window's samples, at most a few per pixel column (every k-th
  // sample, exact values); the record itself keeps them all for exports and readers
  let first = 0;
  while (first < strip.t.length && strip.t[first] < tStart) first++;
  const room = Math.max(200, PER_PIXEL * (ui.plot.clientWidth || 600));
  const k = Math.max(1, Math.ceil((strip.t.length - first) / room));
  const pick = (a) => {
    if (k === 1 && first === 0) return a;
    const out = [];
    for (let i = first; i < a.length; i += k) out.push(a[i]);
    return out;
  };
  const shownT = pick(strip.t);
  strip.shownStride = k;
  const n = strip.names.length;
  // One axis, one band per channel: each band has its own scale (ticks in its own unit)
  // and its name written on it.  A band's scale only grows after RESET, so a trace keeps
  // its place as the strip scrolls.  One axis draws in a third of the time of n subplots.
  const BAND = 0.84;
  const layout = {
    margin: { l: s.marginL, r: 12, t: 8, b: s.marginB }, paper_bgcolor: "#fffdf7",
    plot_bgcolor: "#fffdf7", showlegend: false, font: { size: s.font },
    xaxis: { range: [tStart, tStart + w], dtick: Number(ui.tdiv.value), tick0: 0,
             title: { text: `computer time, s (${ui.tdiv.value} s per division)` },
             showgrid: true, gridcolor: "#d8d3c4", zeroline: false },
    yaxis: { range: [-0.04, n + 0.02], tickvals: [], ticktext: [], showgrid: true,
             gridcolor: "#ebe6d8", zeroline: false, fixedrange: true },
    datarevision: (drawRecorder.rev = (drawRecorder.rev ?? 0) + 1),
  };
  strip.bands = [];
  const labels = [];
  const traces = strip.names.map((name, j) => {
    const c = channel(name);
    const f = factor(c, strip.physical);
    const colour = COLOURS[j % COLOURS.length];
    const vals = pick(strip.v[j]).map((v) => v * f);
    const key = `${name}-${strip.physical}`;
    const seen = strip.scales[key] ?? (strip.scales[key] = { lo: Infinity, hi: -Infinity });
    for (const v of vals) if (Number.isFinite(v)) { seen.lo = Math.min(seen.lo, v); seen.hi = Math.max(seen.hi, v); }
    const [lo, hi, step] = niceRange(seen.lo, seen.hi);
    const base = n - 1 - j;
    const map = (v) => base + ((v - lo) / (hi - lo)) * BAND;
    for (let v = lo; v <= hi + step * 1e-6; v += step) {
      layout.yaxis.tickvals.push(map(v));
      // a band's lowest label would touch the top label of the band below it
      layout.yaxis.ticktext.push(v === lo && j < n - 1 ? "" : tickText(v, step));
    }
    strip.bands.push({ name, lo, hi, base, band: BAND });
    labels.push({ text: shortTitle(c, strip.physical), colour, y: base + BAND });
    return { x: shownT, y: vals.map(map), type: "scatter", mode: "lines", name: shortTitle(c, strip.physical),
             line: { color: colour, width: s.line }, hoverinfo: "skip" };
  });
  // relay switchings: one trace of dotted strokes across every band
  const mx = [], my = [];
  for (const t of st.relayTimes) {
    if (t >= tStart && t <= t1) { mx.push(t, t, null); my.push(-0.04, n, null); }
  }
  traces.push({ x: mx, y: my, type: "scatter", mode: "lines", name: "relay switchings",
                hoverinfo: "skip", line: { color: "#d9a400", width: 1, dash: "dot" } });
  Plotly.react(ui.plot, traces, layout, plotConfig);
  placeLabels(labels, layout, s);
  ui.plot.dataset.units = strip.physical ? "physical" : "volts";
}

/** Bounds and tick step for a band: round numbers, two or three intervals. */
function niceRange(lo, hi) {
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [-1, 1, 1];
  if (hi - lo < 1e-9 * Math.max(1, Math.abs(hi))) { lo -= Math.max(1e-3, Math.abs(lo) * 0.1); hi += Math.max(1e-3, Math.abs(hi) * 0.1); }
  const raw = (hi - lo) / 2.5;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((x) => x >= raw) ?? 10 * mag;
  return [Math.floor(lo / step) * step, Math.ceil(hi / step) * step, step];
}

function tickText(v, step) {
  const x = Math.abs(v) < step * 1e-6 ? 0 : v;
  const text = step < 1e-4 || step >= 1e6 ? (x === 0 ? "0" : x.toExponential(1))
    : x.toFixed(Math.max(0, -Math.floor(Math.log10(step) + 1e-9)));
  return text.replace(/-/g, "\u2212");       // a minus sign, as the plotter's ticks
}

/** Each band's name and unit, written level on the band (HTML over the plot: cheaper for
 * Plotly to redraw than annotations). */
function placeLabels(labels, layout, s) {
  let box = ui.plot.parentElement.querySelector(".bandnames");
  if (!box) {
    box = el("div", { className: "bandnames" });
    ui.plot.parentElement.append(box);
  }
  const key = labels.map((l) => l.text).join("|") + `|${ui.plot.clientHeight}|${ui.plot.offsetTop}|${s.font}`;
  if (box.dataset.key === key) return;
  box.dataset.key = key;
  const [r0, r1] = layout.yaxis.range;
  const top = ui.plot.offsetTop + layout.margin.t;
  const h = ui.plot.clientHeight - layout.margin.t - layout.margin.b;
  box.replaceChildren(...labels.map((l) => el("span", {
    className: "bandname", style: `top:${top + ((r1 - l.y) / (r1 - r0)) * h}px; left:${ui.plot.offsetLeft + layout.margin.l + 4}px; color:${l.colour}; font-size:${s.font}px` }, l.text)));
}
