// The X–Y plotter: the pen draws one channel against another on paper that RESET renews.
//
// The ink is kept here in volts (of the physical sign), so the same paper can be shown in
// volts or in physical units, and re-drawn in presentation mode without losing a point.
// With "keep paper", RESET moves the run's ink to an overlay in its own colour, labelled
// with the settings it ran at, as the thesis's figures overlay several runs.

import { $, append, channel, on, st } from "./state.js";
import { axisTitle, factor, sign } from "./units.js";
import { plotConfig, plotStyle } from "./layout.js";

export const XY_POINTS = 6000;     // ink on the paper before the oldest is recycled
const RUN_COLOURS = ["#8a8a8a", "#b04a00", "#2e8b57", "#7a3fa0", "#c0392b", "#1b7f9e"];
const PEN_COLOUR = "#1f3b99";

const ui = {};
const paper = { x: [], y: [], newX: [], newY: [], overlays: [], physical: true, penDown: true };
st.plotter = paper;

export function initPlotter() {
  Object.assign(ui, { plot: $("#xy"), x: $("#xy-x"), y: $("#xy-y"), pen: $("#pen"),
                      clear: $("#clear-xy"), keep: $("#keep-paper"), units: $("#xy-units") });
  ui.x.addEventListener("change", () => { clearOverlays(); clearPaper(); });
  ui.y.addEventListener("change", () => { clearOverlays(); clearPaper(); });
  ui.clear.addEventListener("click", () => { clearOverlays(); clearPaper(); });
  ui.pen.addEventListener("change", () => setPen(ui.pen.checked));
  ui.units.addEventListener("change", () => {
    paper.physical = ui.units.value === "physical";
    redraw();
  });
  on("hello", onHello);
  on("fresh-paper", newRun);
  on("samples", onSamples);
  on("settings", () => {
    if (paper.settings && st.mode === "OPERATE"
        && JSON.stringify(snapshot()) !== JSON.stringify(paper.settings)) paper.changedWhileRunning = true;
    if (paper.x.length === 0) redraw();
  });
  on("layout", redraw);
}

function setPen(down) {
  paper.penDown = down;
  ui.pen.checked = down;
}

function onHello(h) {
  const names = h.channels.map((c) => new Option(c.label || c.name, c.name));
  const xy = h.plot?.xy ?? [h.channels[0]?.name, h.channels[1]?.name];
  ui.x.replaceChildren(...names.map((o) => o.cloneNode(true)));
  ui.y.replaceChildren(...names);
  ui.x.value = xy[0];
  ui.y.value = xy[1];
  st.runs = 1;
  clearOverlays();
  clearPaper();
}

function clearOverlays() { paper.overlays = []; }

function snapshot() {
  return { pots: { ...st.pots }, parameters: { ...st.parameters },
           errors: JSON.parse(JSON.stringify(st.hardwareErrors)) };
}

/** A run's settings in a few words: what differs from the patch's own, as they were when
 * the pen started drawing it (and a word if they changed while it ran). */
export function runLabel(at = paper.settings ?? snapshot()) {
  const h = st.hello;
  const changed = [];
  for (const p of h.pots) {
    const v = at.pots[p.name];
    if (v !== undefined && Math.abs(v - p.setting) > 5e-7) changed.push(`${p.name} = ${v.toFixed(3)}`);
  }
  for (const p of h.parameters) {
    const v = at.parameters[p.name];
    if (v !== undefined && v !== p.value) changed.push(`${p.name} = ${v}`);
  }
  const on = Object.entries(at.errors).filter(([, f]) => Object.values(f).some((v) => v !== 0));
  if (on.length) changed.push(`errors on ${on.map(([k]) => k).join(", ")}`);
  const words = changed.length
    ? changed.slice(0, 3).join(", ") + (changed.length > 3 ? ` and ${changed.length - 3} more` : "")
    : "the patch's settings";
  return `run ${st.runs}: ${words}${paper.changedWhileRunning ? " (changed while running)" : ""}`;
}

function newRun() {
  if (ui.keep.checked && paper.x.length > 1) {
    paper.overlays.push({ x: paper.x, y: paper.y, label: runLabel(),
                          colour: RUN_COLOURS[paper.overlays.length % RUN_COLOURS.length] });
  } else if (!ui.keep.checked) {
    clearOverlays();
  }
  st.runs += 1;
  clearPaper();
}

function clearPaper() {
  paper.settings = null;          // taken again when the pen starts this run
  paper.changedWhileRunning = false;
  paper.x = [];
  paper.y = [];
  paper.newX = [];
  paper.newY = [];
  redraw();
}

function axes() {
  return [channel(ui.x.value), channel(ui.y.value)];
}

function onSamples({ n, c, vals }) {
  if (!paper.penDown) return;
  if (!paper.settings) paper.settings = snapshot();
  const [cx, cy] = axes();
  if (!cx || !cy) return;
  const ix = cx.index, iy = cy.index, sx = sign(cx), sy = sign(cy);
  for (let i = 0; i < n; i++) {
    paper.newX.push(sx * vals[i * c + ix]);
    paper.newY.push(sy * vals[i * c + iy]);
  }
  // Ink the paper cannot keep is not worth holding while no frame is drawn (a hidden tab).
  const extra = paper.newX.length - XY_POINTS;
  if (extra > 0) { paper.newX.splice(0, extra); paper.newY.splice(0, extra); }
}

export function plotterDue() { return paper.newX.length > 0; }

/** Put the new ink on the paper (one extendTraces). */
export function drawPlotter() {
  const [cx, cy] = axes();
  const fx = factor(cx, paper.physical), fy = factor(cy, paper.physical);
  const nx = paper.newX, ny = paper.newY;
  paper.newX = [];
  paper.newY = [];
  for (let i = 0; i < nx.length; i++) { paper.x.push(nx[i]); paper.y.push(ny[i]); }
  const over = paper.x.length - XY_POINTS;
  if (over > 0) { paper.x.splice(0, over); paper.y.splice(0, over); }
  Plotly.extendTraces(ui.plot, { x: [nx.map((v) => v * fx)], y: [ny.map((v) => v * fy)] },
                      [0], XY_POINTS);
}

/** Everything on the paper again, in the present units and style. */
export function redraw() {
  if (!st.hello) return;
  const [cx, cy] = axes();
  if (!cx || !cy) return;
  const s = plotStyle();
  const fx = factor(cx, paper.physical), fy = factor(cy, paper.physical);
  const scale = (a, f) => a.map((v) => v * f);
  append(paper.x, paper.newX);
  append(paper.y, paper.newY);
  paper.newX = [];
  paper.newY = [];
  const over = paper.x.length - XY_POINTS;
  if (over > 0) { paper.x.splice(0, over); paper.y.splice(0, over); }
  const traces = [{ x: scale(paper.x, fx), y: scale(paper.y, fy), type: "scatter",
                    mode: "lines", name: paper.overlays.length ? `${runLabel()} (now)` : "pen",
                    line: { color: PEN_COLOUR, width: s.line } }];
  const check = st.hello.check_curve;
  if (check) {
    traces.push({ x: scale(check.x, fx), y: scale(check.y, fy), type: "scatter", mode: "markers",
                  name: check.label, marker: { color: "#b04a00", size: s.marker, symbol: "circle-open" } });
  }
  for (const o of paper.overlays) {
    traces.push({ x: scale(o.x, fx), y: scale(o.y, fy), type: "scatter", mode: "lines",
                  name: o.label, line: { color: o.colour, width: s.line * 0.75 } });
  }
  const legend = traces.length > 1;
  const top = legend ? s.font * 2.2 : 10;
  // an axis title longer than its axis (a small plotter in large type) takes two lines
  const xt = wrapped(axisTitle(cx, paper.physical), ui.plot.clientWidth - s.marginL - 16, s.font);
  const yt = wrapped(axisTitle(cy, paper.physical), ui.plot.clientHeight - s.marginB - top, s.font);
  Plotly.react(ui.plot, traces, {
    margin: { l: s.marginL + (yt.lines - 1) * s.font * 1.2, r: 16, t: top,
              b: s.marginB + (xt.lines - 1) * s.font * 1.2 },
    paper_bgcolor: "#fffdf7", plot_bgcolor: "#fffdf7", uirevision: `${cx.name}-${cy.name}-${paper.physical}`,
    xaxis: { title: { text: xt.text }, zeroline: true },
    yaxis: { title: { text: yt.text }, zeroline: true },
    showlegend: legend, legend: { orientation: "h", x: 0, y: 1.02, yanchor: "bottom" },
    font: { size: s.font },
  }, plotConfig);
  ui.plot.dataset.units = paper.physical ? "physical" : "volts";
  ui.plot.setAttribute("aria-label", `X–Y plotter: ${axisTitle(cy, paper.physical)} against ${axisTitle(cx, paper.physical)}`);
}

/** ``text`` as one line; or, when that is longer than ``room`` pixels at ``font`` px (a
 * glyph is about 0.55 em wide), broken before its "(1 V = ...)"; or, when even that
 * does not fit, without it (the axes menu still reads the plot in volts). */
function wrapped(text, room, font) {
  const fits = (t) => t.length * 0.55 * font <= room;
  const cut = text.indexOf(" (");
  if (cut < 0 || fits(text)) return { text, lines: 1 };
  const head = text.slice(0, cut);
  const tail = text.slice(cut + 1);
  if (fits(head) && fits(tail)) return { text: `${head}<br>${tail}`, lines: 2 };
  return { text: head, lines: 1 };
}

export function initPen() { setPen(true); }
