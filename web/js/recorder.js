// The time recorder: a strip chart with one strip per channel, each with its own axis in
// volts or in its physical unit, ten divisions of the chosen time/div across, and the
// relay switchings marked.  RESET starts a fresh strip.

import { $, channel, el, on, st } from "./state.js";
import { factor, shortTitle, sign } from "./units.js";
import { plotConfig, plotStyle } from "./layout.js";

export const REC_POINTS = 5000;     // samples per channel kept
const COLOURS = ["#1f3b99", "#b04a00", "#2e8b57", "#7a3fa0", "#c0392b", "#1b7f9e", "#6b5b00", "#444"];

const ui = {};
const strip = { names: [], t: [], v: [], newT: [], newV: [], physical: true, dirty: false };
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
}

export function recorderDue() { return strip.newT.length > 0 || strip.dirty; }

function span() { return 10 * Number(ui.tdiv.value); }

/** New samples onto the strip, the window scrolled, and one Plotly.react. */
export function drawRecorder() {
  if (!st.hello) return;
  const s = plotStyle();
  strip.t.push(...strip.newT);
  strip.newV.forEach((a, k) => strip.v[k].push(...a));
  strip.newT = [];
  strip.newV = strip.names.map(() => []);
  strip.dirty = false;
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
  const n = strip.names.length;
  const gap = n > 1 ? 0.06 : 0;
  const h = n ? (1 - gap * (n - 1)) / n : 1;
  const layout = {
    margin: { l: s.marginL, r: 12, t: 8, b: s.marginB }, paper_bgcolor: "#fffdf7",
    plot_bgcolor: "#fffdf7", showlegend: false, font: { size: s.font },
    xaxis: { range: [tStart, tStart + w], dtick: Number(ui.tdiv.value), tick0: 0,
             title: { text: `computer time, s (${ui.tdiv.value} s per division)` },
             showgrid: true, gridcolor: "#d8d3c4", anchor: n ? `y${n > 1 ? n : ""}` : "y" },
    shapes: [], annotations: [], datarevision: (drawRecorder.rev = (drawRecorder.rev ?? 0) + 1),
  };
  const traces = strip.names.map((name, k) => {
    const c = channel(name);
    const f = factor(c, strip.physical);
    const axis = k === 0 ? "yaxis" : `yaxis${k + 1}`;
    const top = 1 - k * (h + gap);
    layout[axis] = { domain: [Math.max(0, top - h), top], automargin: true, zeroline: true,
                     gridcolor: "#e6e1d3", nticks: s.ticks };
    // each strip's name and unit written on the strip itself, level, as on a chart recorder
    layout.annotations.push({ text: shortTitle(c, strip.physical), xref: "paper", x: 0.005,
                              xanchor: "left", yref: `${k === 0 ? "y" : `y${k + 1}`} domain`, y: 1,
                              yanchor: "top", showarrow: false, bgcolor: "rgba(255,253,247,0.8)",
                              font: { color: COLOURS[k % COLOURS.length], size: s.font } });
    return { x: strip.t, y: strip.v[k].map((v) => v * f), type: "scatter", mode: "lines",
             name: shortTitle(c, strip.physical), xaxis: "x", yaxis: k === 0 ? "y" : `y${k + 1}`,
             line: { color: COLOURS[k % COLOURS.length], width: s.line } };
  });
  for (const t of st.relayTimes) {
    if (t >= tStart && t <= t1) {
      layout.shapes.push({ type: "line", x0: t, x1: t, yref: "paper", y0: 0, y1: 1,
                           line: { color: "#d9a400", width: 1, dash: "dot" } });
    }
  }
  if (layout.shapes.length > 200) layout.shapes = layout.shapes.slice(-200);
  Plotly.react(ui.plot, traces, layout, plotConfig);
  ui.plot.dataset.units = strip.physical ? "physical" : "volts";
}
