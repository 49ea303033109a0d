// The patch board: the running patch drawn as the thesis draws its circuits, live.
//
// The drawing comes from the patch file (GET /api/board/{id}): one symbol per computing
// element, a pot circle on each wire that has one, one wire per input connection with its
// gain marked, dashed links from a relay driver to its relay and from a relay to its
// contacts and IC switches.  elkjs (from npm, served at /vendor/elk.bundled.js) lays it out
// with its layered algorithm, ports on the symbols' sides and orthogonal wires, once per
// patch and once per collapse or expand of a sub-circuit; each frame only changes texts,
// colours and the contacts' blades (applyBoard), never the layout.

import { $, el, on, st } from "./state.js";
import { registerView, relayout } from "./layout.js";
import { select } from "./pots.js";
import { hasUnit, prettyUnit } from "./units.js";
import { applyDiscrete as writeDiscrete, applyValues, buildGraph, defaultFolded, indexBoard,
         renderBoard } from "./board-draw.js";

const ui = {};
let board = null;            // the description from the server
let live = null;             // id -> {g, volts, bar} of what applyBoard touches
let collapsed = new Set();   // groups drawn as one box
let elk = null;
let dirty = false;
let gen = 0;                 // layouts in flight: a stale one is dropped
const latest = { volts: {}, relays: {}, lamps: {} };
st.boardMs = [];             // time to apply one update, ms (bench/console.py reads it)
st.boardLog = [];            // each change of a contact's drawing: {t, element, state}

export function initBoard() {
  const view = el("div", { id: "view-board", className: "view boardview" },
    el("div", { className: "row" },
      el("span", { className: "muted small", id: "board-legend" },
        "click a pot to turn it · hover any element for what it does · click a sub-circuit's title to fold it"),
      el("span", { className: "spacer" }),
      el("button", { type: "button", id: "board-open", title: "draw every sub-circuit open, element by element" }, "open all"),
      el("button", { type: "button", id: "board-fold", title: "fold every sub-circuit (engine, compressor, …) into one box" }, "fold all"),
      el("button", { type: "button", id: "board-wide", "aria-pressed": "false",
                     title: "give the board most of the screen's width (the plotter narrows)" }, "wide"),
      el("button", { type: "button", id: "board-fit", title: "zoom back to the whole board (the wheel zooms, dragging pans)" }, "fit"),
      el("label", { title: "the teaching notes of this patch, beside the board" },
         el("input", { type: "checkbox", id: "board-teach-on", checked: true }), " notes")),
    el("div", { className: "boardwrap" },
      el("div", { id: "board", role: "img", "aria-label": "patch board" }),
      el("aside", { id: "board-teach", className: "teach" })),
    el("div", { id: "board-tip", className: "tip", role: "tooltip", hidden: true }));
  registerView("stage", { id: "board", title: "Patch board", element: view,
                          help: "the running patch as a circuit: amplifiers, pots, relays, live volts" });
  // shown the first time, the board takes most of the width (the plotter narrows); the
  // "wide" button gives the plotter its half back
  $("#tab-board").addEventListener("click", () => {
    if (ui.widened) return;
    ui.widened = true;
    setWide(true);
  });
  Object.assign(ui, { view, host: view.querySelector("#board"), tip: view.querySelector("#board-tip"),
                      teach: view.querySelector("#board-teach") });
  view.querySelector("#board-teach-on").addEventListener("change", (ev) => {
    ui.teach.hidden = !ev.target.checked;
  });
  view.querySelector("#board-open").addEventListener("click", () => { collapsed = new Set(); redraw(); });
  view.querySelector("#board-fold").addEventListener("click", () => {
    collapsed = new Set(board.groups.filter((g) => !g.parent).map((g) => g.id));
    redraw();
  });
  view.querySelector("#board-wide").addEventListener("click", () => {
    setWide(!document.body.classList.contains("board-wide"));
  });
  view.querySelector("#board-fit").addEventListener("click", () => zoomTo(null));
  on("hello", load);
  on("state", (s) => {
    Object.assign(latest.volts, s.volts ?? {});
    latest.relays = { ...latest.relays, ...(s.relays ?? {}) };
    latest.lamps = s.lamps ?? {};
    dirty = true;
    applyDiscrete();
  });
  on("samples", onSamples);
  on("events", (events) => {
    for (const e of events) {
      if (e.kind === "relay") latest.relays[e.element] = e.value === 1;
      else if (e.kind === "overload" && latest.lamps[e.element] == null) {
        latest.lamps = { ...latest.lamps, [e.element]: e.t };
      }
    }
    dirty = true;
    applyDiscrete();      // a lamp and a contact change with the event, as the lamps do
  });
  on("settings", () => { dirty = true; });
  on("fresh-paper", () => { latest.lamps = {}; dirty = true; applyDiscrete(); });
  on("pot-selected", () => { dirty = true; markSelected(); });
  on("layout", () => {
    if (pendingDraw && pendingDraw === gen && !ui.view.hidden) { pendingDraw = 0; draw(gen); }
  });
}

// channels carry every sample: the board's numbers on those elements follow them frame by
// frame; the other amplifiers follow the state message (a few times a second), as the meter
let chanOf = [];
function onSamples({ n, c, vals }) {
  if (!n) return;
  const base = (n - 1) * c;
  for (let j = 0; j < chanOf.length; j++) if (chanOf[j]) latest.volts[chanOf[j]] = vals[base + j];
  dirty = true;
}

async function load(h) {
  const my = ++gen;
  live = null;               // nothing to update until the new patch is drawn
  const r = await fetch(`/api/board/${encodeURIComponent(h.patch.id)}`);
  if (!r.ok || my !== gen) return;
  const b = await r.json();
  if (my !== gen) return;
  board = indexBoard(b);
  // a large patch opens with its sub-circuits folded, as the thesis draws Fig. 27 (a
  // patch may say which with [board] folded = [...])
  collapsed = defaultFolded(board);
  latest.volts = {};
  latest.relays = {};
  latest.lamps = {};
  // a sample is the signal's own volts (docs/protocol.md), what the meter reads
  chanOf = h.channels.map((ch) => ch.element);
  showTeach();
  // the layout is worked out when the board is first shown, not on pages that never look
  if (ui.view.hidden) pendingDraw = my;
  else await draw(my);
}

let pendingDraw = 0;

function showTeach() {
  const t = board.teach ?? {};
  const parts = [];
  parts.push(el("h3", {}, board.figure && /^\d/.test(board.figure) ? `Fig. ${board.figure}` : board.title));
  if (t.shows) parts.push(el("p", {}, t.shows));
  for (const eq of board.equations ?? []) parts.push(el("p", { className: "eq" }, eq));
  if (t.try?.length) {
    parts.push(el("h4", {}, "Try"));
    parts.push(el("ul", {}, ...t.try.map((x) => el("li", {}, x))));
  }
  if (t.watch) parts.push(el("p", { className: "muted" }, t.watch));
  ui.teach.replaceChildren(...parts);
}

// ---- drawing (board-draw.js) and the console's own handling of it ----------------------

let laidOut = null;
async function draw(my) {
  const graph = buildGraph(board, collapsed);
  if (!elk && typeof window.ELK === "undefined") {
    // a deployment without elkjs (npm) still runs the console; the board says what is missing
    ui.host.replaceChildren(el("p", { className: "warn" }, "the patch board needs its layout " +
      "engine, elkjs, which is not installed on this server: run 'make console' (it runs " +
      "'npm ci') and reload"));
    return;
  }
  if (!elk) elk = new window.ELK();
  let out;
  try {
    out = await elk.layout(graph);
  } catch (err) {
    ui.host.replaceChildren(el("p", { className: "warn" }, `the board could not be laid out: ${err.message ?? err}`));
    return;
  }
  if (my !== gen) return;
  laidOut = out;
  st.boardLayout = out;
  render(out);
}

let drawing = null;

function render(out) {
  drawing = renderBoard(board, out, collapsed);
  live = drawing.live;
  const root = drawing.root;
  ui.host.replaceChildren(root);
  wireZoom(root, out);
  root.addEventListener("pointermove", hover);
  root.addEventListener("pointerleave", () => { ui.tip.hidden = true; });
  root.addEventListener("click", click);
  root.addEventListener("keydown", (ev) => { if (ev.key === "Enter") click(ev); });
  markSelected();
  dirty = true;
  applyDiscrete();
  applyBoard(true);         // a board just drawn shows its numbers at once
}

function markSelected() {
  for (const p of ui.host.querySelectorAll(".pot")) {
    p.classList.toggle("selected", p.dataset.pot === st.selectedPot);
  }
}

// ---- live values -----------------------------------------------------------------------
// Volts and pot settings are written at most ten times a second (applyBoard, from the
// console's frame loop); a lamp or a contact changes as its event arrives (applyDiscrete).

/** Apply the latest values to the drawing: texts, colours and blades only. */
let lastApplied = 0;
const MIN_GAP_MS = 100;      // numbers a class can read: ten updates a second at most

export function applyBoard(now = false) {
  if (!dirty || !live || ui.view.hidden) return;
  const t0 = performance.now();
  if (!now && t0 - lastApplied < MIN_GAP_MS) return;
  lastApplied = t0;
  dirty = false;
  applyValues(board, drawing, { volts: latest.volts, pots: st.pots });
  st.boardMs.push(performance.now() - t0);
  if (st.boardMs.length > 500) st.boardMs.shift();
}

/** Overloads (latched red) and relay contacts: applied as their events arrive. */
function applyDiscrete() {
  if (!live) return;
  for (const c of writeDiscrete(drawing, latest)) {
    if (c.type === "switch") st.boardLog.push({ t: st.lastT, element: c.element, state: c.state });
  }
  if (st.boardLog.length > 5000) st.boardLog.splice(0, 1000);
}

// ---- hover and click -------------------------------------------------------------------

function describe(eid) {
  const e = board.byId.get(eid);
  const ins = board.wires.filter((w) => w.to === eid);
  const lines = [el("b", {}, `${eid} — ${e.type}`), el("div", {}, e.meaning || "")];
  const eqs = [];
  if (e.ic !== undefined) eqs.push(`IC ${e.ic}`);
  if (e.limit) eqs.push(`limit ${JSON.stringify(e.limit)}`);
  if (e.volts !== undefined) eqs.push(`${e.volts} V`);
  if (e.kind) eqs.push(`${e.kind} ${e.type}`);
  if (e.when) eqs.push(`energized when the driver's input is ${e.when}`);
  if (eqs.length) lines.push(el("div", { className: "muted" }, eqs.join(" · ")));
  if (ins.length) {
    lines.push(el("div", {}, "inputs: " + ins.map((w) => {
      const pot = w.pot ? ` × ${w.pot} (${(st.pots[w.pot] ?? 0).toFixed(3)})` : "";
      const gain = w.gain !== null ? ` gain ${+w.gain.toPrecision(3)}` : ` (${w.port})`;
      return `${w.from}${pot}${gain}`;
    }).join(", ")));
  }
  for (const c of board.controls.filter((x) => x.to === eid)) {
    lines.push(el("div", {}, c.kind === "driver" ? `driven by ${c.from}`
      : c.kind === "ic" ? `held at its IC while ${c.from} is ${c.when}` : `a contact of relay ${c.from}`));
  }
  const v = latest.volts[eid];
  if (v !== undefined) {
    const ch = st.hello.channels.find((x) => x.element === eid && hasUnit(x));
    const phys = ch ? ` = ${+(v * ch.per_volt).toPrecision(4)} ${prettyUnit(ch.unit)} (${ch.label || ch.name})` : "";
    lines.push(el("div", {}, `now ${v.toFixed(3)} V${phys}`));
  }
  if (latest.lamps[eid] != null) lines.push(el("div", { className: "warn" }, `overloaded at t = ${latest.lamps[eid].toFixed(3)} s`));
  return lines;
}

function describePot(name) {
  const p = st.hello.pots.find((q) => q.name === name);
  return [el("b", {}, `pot ${name}: ${(st.pots[name] ?? 0).toFixed(3)}`), el("div", {}, p?.meaning ?? ""),
          el("div", { className: "muted" }, st.controller ? "click to put it in the control bar" : "watch only")];
}

function hover(ev) {
  const pot = ev.target.closest?.(".pot");
  const elg = ev.target.closest?.(".element");
  const grp = ev.target.closest?.(".group");
  let body = null;
  if (pot) body = describePot(pot.dataset.pot);
  else if (elg) body = describe(elg.dataset.element);
  else if (grp) {
    const g = board.groupById.get(grp.dataset.group);
    body = [el("b", {}, g.title), el("div", {}, `sub-circuit ${g.patch}; click its title to ${collapsed.has(g.id) ? "open" : "fold"} it`)];
  }
  if (!body) { ui.tip.hidden = true; return; }
  ui.tip.replaceChildren(...body);
  ui.tip.hidden = false;
  const box = ui.view.getBoundingClientRect();
  const x = Math.min(ev.clientX - box.left + 14, box.width - 330);
  ui.tip.style.left = `${Math.max(0, x)}px`;
  ui.tip.style.top = `${ev.clientY - box.top + 14}px`;
}

function click(ev) {
  const pot = ev.target.closest?.(".pot");
  if (pot) {
    select(pot.dataset.pot);
    const dial = $("#knob-dial");
    if (!dial.disabled) dial.focus();
    return;
  }
  const grp = ev.target.closest?.(".group");
  if (grp && (ev.target.classList.contains("gtitle") || grp.classList.contains("folded"))) {
    const gid = grp.dataset.group;
    if (collapsed.has(gid)) collapsed.delete(gid); else collapsed.add(gid);
    redraw();
  }
}

function setWide(on_) {
  document.body.classList.toggle("board-wide", on_);
  ui.view.querySelector("#board-wide").setAttribute("aria-pressed", String(on_));
  relayout();
}

function redraw() {
  if (!board) return;
  draw(gen);
}

// zoom and pan change the viewBox only: the layout stays as it is
let view0 = null;
function zoomTo(box) {
  const svgEl = ui.host.querySelector("#board-svg");
  if (!svgEl || !view0) return;
  const b = box ?? view0;
  svgEl.setAttribute("viewBox", b.map((v) => v.toFixed(1)).join(" "));
  svgEl.dataset.zoom = String(+(view0[2] / b[2]).toFixed(3));
}

function wireZoom(svgEl, out) {
  view0 = [0, 0, out.width, out.height];
  const current = () => svgEl.getAttribute("viewBox").split(" ").map(Number);
  const toUser = (ev) => {
    const pt = new DOMPoint(ev.clientX, ev.clientY).matrixTransform(svgEl.getScreenCTM().inverse());
    return [pt.x, pt.y];
  };
  svgEl.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const [x, y, w, h] = current();
    const k = ev.deltaY < 0 ? 1 / 1.25 : 1.25;
    const nw = Math.min(view0[2] * 1.5, Math.max(view0[2] / 12, w * k));
    const f = nw / w;
    const [px, py] = toUser(ev);
    zoomTo([px - (px - x) * f, py - (py - y) * f, w * f, h * f]);
  }, { passive: false });
  let drag = null;
  svgEl.addEventListener("pointerdown", (ev) => {
    if (ev.target.closest(".pot, .group")) return;
    drag = { at: toUser(ev), box: current() };
  });
  svgEl.addEventListener("pointermove", (ev) => {
    if (!drag || !(ev.buttons & 1)) { drag = null; return; }
    const [ux, uy] = toUser(ev);
    const [x, y, w, h] = current();
    zoomTo([x - (ux - drag.at[0]), y - (uy - drag.at[1]), w, h]);
  });
  svgEl.addEventListener("pointerup", () => { drag = null; });
  svgEl.addEventListener("dblclick", () => zoomTo(null));
}

