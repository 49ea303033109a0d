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

const SVG = "http://www.w3.org/2000/svg";
const AMPS = new Set(["summer", "integrator", "highgain", "multiplier", "divider", "funcgen"]);
const SIZE = { summer: [60, 50], integrator: [70, 50], highgain: [60, 50], multiplier: [52, 52],
               divider: [52, 52], funcgen: [60, 44], reference: [58, 30], relay: [46, 34],
               switch: [64, 50], pot: [34, 34], group: [150, 60] };

const TOP = 10;                                      // room for a limiter's diodes, the IC mark
const BOTTOM = (e) => (e.type === "relay" ? 4 : 20); // room for the volts under the symbol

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

function svg(tag, attrs = {}, ...children) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  e.append(...children.filter((c) => c !== null && c !== undefined));
  return e;
}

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
  board = b;
  // a large patch opens with its sub-circuits folded, as the thesis draws Fig. 27 (a
  // patch may say which with [board] folded = [...])
  const top = board.groups.filter((g) => !g.parent).map((g) => g.id);
  collapsed = new Set(board.hints?.folded ?? (board.elements.length > 24 ? top : []));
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

// ---- the graph for elkjs --------------------------------------------------------------

function groupOf(eid) {
  // the outermost collapsed group holding the element, or null
  const e = board.byId.get(eid);
  let g = e?.group ?? null;
  let shown = null;
  while (g) {
    if (collapsed.has(g)) shown = g;
    g = board.groupById.get(g)?.parent ?? null;
  }
  return shown;
}

function nodeFor(eid) {
  const g = groupOf(eid);
  return g ? `grp:${g}` : `el:${eid}`;
}

function buildGraph() {
  board.byId = new Map(board.elements.map((e) => [e.id, e]));
  board.groupById = new Map(board.groups.map((g) => [g.id, g]));
  const ins = new Map(board.elements.map((e) => [e.id, 0]));
  for (const w of board.wires) ins.set(w.to, (ins.get(w.to) ?? 0) + 1);
  const containers = new Map();           // group id (or "") -> children
  const root = { id: "root", children: [], edges: [], layoutOptions: {
    "elk.algorithm": "layered", "elk.direction": "RIGHT", "elk.edgeRouting": "ORTHOGONAL",
    "elk.hierarchyHandling": "INCLUDE_CHILDREN", "elk.json.edgeCoords": "ROOT",
    "elk.json.shapeCoords": "ROOT",
    "elk.layered.spacing.nodeNodeBetweenLayers": "34", "elk.spacing.nodeNode": "22",
    "elk.spacing.edgeNode": "12", "elk.spacing.edgeEdge": "8",
    "elk.layered.spacing.edgeNodeBetweenLayers": "12",
    "elk.layered.nodePlacement.strategy": "NETWORK_SIMPLEX",
    "elk.layered.crossingMinimization.strategy": "LAYER_SWEEP",
    "elk.padding": "[top=16,left=16,bottom=16,right=16]",
    ...(board.hints?.elk ?? {}) } };
  containers.set("", root);
  const groupNode = (gid) => {
    if (containers.has(gid)) return containers.get(gid);
    const g = board.groupById.get(gid);
    const parent = g.parent && !collapsed.has(g.parent) ? groupNode(g.parent) : root;
    const node = { id: `grp:${gid}`, children: [], labels: [{ text: g.title, width: 8 * g.title.length, height: 16 }],
                   layoutOptions: { "elk.padding": "[top=30,left=12,bottom=12,right=12]",
                                    "elk.nodeLabels.placement": "[H_LEFT, V_TOP, INSIDE]" } };
    parent.children.push(node);
    containers.set(gid, node);
    return node;
  };
  const collapsedNodes = new Set();
  for (const e of board.elements) {
    const shown = groupOf(e.id);
    if (shown) {
      if (!collapsedNodes.has(shown)) {
        collapsedNodes.add(shown);
        const g = board.groupById.get(shown);
        const parent = g.parent ? (groupOf(`__`) ?? null) : null;
        const host = g.parent && !collapsed.has(g.parent) ? groupNode(g.parent) : root;
        void parent;
        host.children.push({ id: `grp:${shown}`, width: Math.max(SIZE.group[0] + 30, 8 * g.title.length + 20),
                             height: SIZE.group[1], layoutOptions: { "elk.portConstraints": "FREE" } });
      }
      continue;
    }
    const [w, h0] = SIZE[e.type] ?? [50, 40];
    const h = Math.max(h0, 16 * (ins.get(e.id) ?? 0) + 10) + TOP + BOTTOM(e);
    const host = e.group ? groupNode(e.group) : root;
    const node = { id: `el:${e.id}`, width: w, height: h,
                   layoutOptions: { "elk.portConstraints": "FIXED_SIDE" }, ports: [] };
    if (e.type === "switch") {
      // the wires must meet the terminals drawn: energized above, released below
      const sh = h - TOP - BOTTOM(e);
      const at = (pid, x, y, side) => ({ id: `el:${e.id}:${pid}`, width: 4, height: 4, x: x - 2, y: y - 2,
                                         layoutOptions: { "elk.port.side": side } });
      node.layoutOptions["elk.portConstraints"] = "FIXED_POS";
      node.ports.push(at("energized", 0, TOP + sh * 0.28, "WEST"), at("released", 0, TOP + sh * 0.72, "WEST"),
                      at("out", w, TOP + sh / 2, "EAST"), at("ctl", w / 2, 0, "NORTH"));
    }
    host.children.push(node);
  }
  // pots on wires are nodes of their own: a circle between the source and the input
  const edges = [];
  const nodeById = new Map();
  const index = (n) => { nodeById.set(n.id, n); for (const c of n.children ?? []) index(c); };
  index(root);
  const port = (nid, pid, side) => {
    const n = nodeById.get(nid);
    if (!n.ports) return nid;            // a folded sub-circuit: no ports
    const id = `${nid}:${pid}`;
    if (!n.ports.some((p) => p.id === id)) {
      n.ports.push({ id, width: 4, height: 4, layoutOptions: { "elk.port.side": side } });
    }
    return id;
  };
  board.wires.forEach((w, i) => {
    const a = nodeFor(w.from), b = nodeFor(w.to);
    if (a === b && a.startsWith("grp:")) return;    // inside a folded box
    const src = port(a, "out", "EAST");
    const dst = port(b, w.port, w.port === "energized" || w.port === "released" ? "WEST" : "WEST");
    if (w.pot && !b.startsWith("grp:")) {
      const pid = `pot:${i}`;
      const host = nodeById.get(b);
      const parent = findParent(root, host) ?? root;
      const pnode = { id: pid, width: SIZE.pot[0], height: SIZE.pot[1] + 14,
                      layoutOptions: { "elk.portConstraints": "FIXED_SIDE" },
                      ports: [{ id: `${pid}:in`, width: 4, height: 4, layoutOptions: { "elk.port.side": "WEST" } },
                              { id: `${pid}:out`, width: 4, height: 4, layoutOptions: { "elk.port.side": "EAST" } }] };
      parent.children.push(pnode);
      nodeById.set(pid, pnode);
      edges.push({ id: `w${i}a`, sources: [src], targets: [`${pid}:in`] });
      edges.push({ id: `w${i}b`, sources: [`${pid}:out`], targets: [dst] });
    } else {
      edges.push({ id: `w${i}`, sources: [src], targets: [dst] });
    }
  });
  board.controls.forEach((c, i) => {
    const a = nodeFor(c.from), b = nodeFor(c.to);
    if (a === b) return;
    edges.push({ id: `c${i}`, sources: [port(a, "ctl", "SOUTH")], targets: [port(b, "ctl", "NORTH")] });
  });
  root.edges = edges;
  return root;
}

function findParent(n, child) {
  for (const c of n.children ?? []) {
    if (c === child) return n;
    const p = findParent(c, child);
    if (p) return p;
  }
  return null;
}

// ---- drawing ---------------------------------------------------------------------------

function symbol(e, w, h) {
  const g = [];
  const mid = h / 2;
  const tri = (x0) => svg("path", { d: `M${x0} 2 L${w - 2} ${mid} L${x0} ${h - 2} Z`, class: "body" });
  switch (e.type) {
    case "summer":
      g.push(tri(2));
      break;
    case "integrator":
      g.push(svg("rect", { x: 2, y: 6, width: 10, height: h - 12, class: "body cap" }), tri(12));
      g.push(svg("text", { x: 7, y: h - 1, class: "tiny" }, "∫"));
      break;
    case "highgain":
      g.push(tri(2));
      g.push(svg("path", { d: `M${w * 0.38} ${h - 12} h6 v-8 h6`, class: "glyph" }));
      break;
    case "multiplier":
    case "divider":
      g.push(svg("rect", { x: 2, y: 2, width: w - 4, height: h - 4, rx: 4, class: "body" }));
      g.push(svg("text", { x: w / 2, y: h - 8, class: "glyph-t" }, e.type === "multiplier" ? "×" : "÷"));
      break;
    case "funcgen":
      g.push(svg("rect", { x: 2, y: 2, width: w - 4, height: h - 4, class: "body" }));
      g.push(svg("text", { x: w / 2, y: h - 8, class: "glyph-t small" }, "f(x)"));
      break;
    case "reference":
      g.push(svg("rect", { x: 2, y: 2, width: w - 4, height: h - 4, rx: h / 2 - 2, class: "body ref" }));
      break;
    case "relay":
      g.push(svg("rect", { x: 2, y: 4, width: w - 4, height: h - 8, class: "body coil" }));
      g.push(svg("path", { d: `M4 ${h - 6} L${w - 4} 6`, class: "glyph" }));
      break;
    case "switch": {
      // the common terminal on the right; the blade swings to the energized (top) or
      // released (bottom) input on the left
      g.push(svg("path", { d: `M0 ${h * 0.28} H8 M0 ${h * 0.72} H8 M${w - 8} ${mid} H${w}`, class: "glyph" }),
             svg("circle", { cx: 8, cy: h * 0.28, r: 3, class: "term" }),
             svg("circle", { cx: 8, cy: h * 0.72, r: 3, class: "term" }),
             svg("circle", { cx: w - 8, cy: mid, r: 3, class: "term" }),
             svg("text", { x: 14, y: h * 0.28 - 4, class: "tiny" }, "E"),
             svg("text", { x: 14, y: h * 0.72 + 10, class: "tiny" }, "R"),
             svg("line", { x1: w - 8, y1: mid, x2: 11, y2: h * 0.28, class: "blade energized" }),
             svg("line", { x1: w - 8, y1: mid, x2: 11, y2: h * 0.72, class: "blade released" }));
      break;
    }
    case "pot":
      g.push(svg("circle", { cx: w / 2, cy: w / 2, r: w / 2 - 2, class: "body potc" }));
      break;
    default:
      g.push(svg("rect", { x: 2, y: 2, width: w - 4, height: h - 4, class: "body" }));
  }
  if (e.limit) {     // diode limiter: a diode in the feedback, drawn above the symbol
    g.push(svg("path", { d: `M${w * 0.45} -9 l7 4 l-7 4 z M${w * 0.45 + 7} -9 v8`, class: "glyph diode" }));
  }
  return g;
}

function potCircle(name, w) {
  const g = svg("g", { class: "pot", "data-pot": name, tabindex: "0" });
  g.append(svg("circle", { cx: w / 2, cy: w / 2, r: w / 2 - 2, class: "body potc" }),
           svg("text", { x: w / 2, y: w / 2 + 4, class: "label small" }, name),
           svg("text", { x: w / 2, y: w + 11, class: "setting" }, "—"));
  return g;
}

let laidOut = null;
async function draw(my) {
  const graph = buildGraph();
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

function render(out) {
  live = new Map();
  const root = svg("svg", { id: "board-svg", viewBox: `0 0 ${out.width} ${out.height}`,
                            preserveAspectRatio: "xMidYMid meet", "data-patch": board.id,
                            "data-folded": [...collapsed].sort().join(" ") });
  const groups = svg("g", { class: "groups" });
  const wires = svg("g", { class: "wires" });
  const nodes = svg("g", { class: "nodes" });
  root.append(groups, wires, nodes);
  const edgeById = new Map((out.edges ?? []).map((e) => [e.id, e]));
  const pathOf = (e) => (e?.sections ?? []).map((s) => {
    const pts = [s.startPoint, ...(s.bendPoints ?? []), s.endPoint];
    return `M${pts.map((p) => `${p.x.toFixed(1)} ${p.y.toFixed(1)}`).join(" L")}`;
  }).join(" ");
  const walk = (n) => {
    for (const c of n.children ?? []) {
      if (c.id.startsWith("grp:")) drawGroup(c, groups, nodes);
      else if (c.id.startsWith("el:")) drawElement(c, nodes);
      else if (c.id.startsWith("pot:")) {
        const w = board.wires[Number(c.id.slice(4))];
        const g = potCircle(w.pot, SIZE.pot[0]);
        g.setAttribute("transform", `translate(${c.x},${c.y})`);
        g.dataset.wire = c.id.slice(4);
        nodes.append(g);
      }
      walk(c);
    }
  };
  walk(out);
  board.wires.forEach((w, i) => {
    const parts = [edgeById.get(`w${i}`), edgeById.get(`w${i}a`), edgeById.get(`w${i}b`)].filter(Boolean);
    const d = parts.map(pathOf).join(" ");
    const gain = w.gain !== null && w.gain !== 1 ? `${+w.gain.toPrecision(3)}` : "";
    const g = svg("g", { class: "wire", "data-from": w.from, "data-to": w.to, "data-port": w.port,
                         "data-gain": w.gain ?? "", "data-pot": w.pot ?? "" },
                  svg("path", { d, class: "line" }));
    const last = parts[parts.length - 1]?.sections?.[0];
    if (gain && last) {
      const p = last.endPoint;
      g.append(svg("text", { x: p.x - 4, y: p.y - 3, class: "gain" }, gain));
    }
    if (!d) g.classList.add("inside");       // folded away in a sub-circuit's box
    wires.append(g);
  });
  board.controls.forEach((c, i) => {
    const e = edgeById.get(`c${i}`);
    if (!e) return;
    wires.append(svg("path", { d: pathOf(e), class: `control ${c.kind}`, "data-from": c.from, "data-to": c.to }));
  });
  for (const gr of board.grounds) {
    const n = live.get(gr.to);
    if (n) n.g.append(svg("text", { x: 1, y: n.h - BOTTOM(gr) + 2, class: "tiny" }, "⏚"));
  }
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

function drawGroup(c, groups, nodes) {
  const gid = c.id.slice(4);
  const g = board.groupById.get(gid);
  const folded = collapsed.has(gid);
  const box = svg("g", { class: `group${folded ? " folded" : ""}`, "data-group": gid,
                         transform: `translate(${c.x},${c.y})` },
    svg("rect", { width: c.width, height: c.height, rx: 6, class: "gbox" }),
    svg("text", { x: 8, y: 18, class: "gtitle" }, `${folded ? "▸" : "▾"} ${g.title}`));
  if (folded) {
    const n = board.elements.filter((e) => groupOf(e.id) === gid).length;
    box.append(svg("text", { x: 8, y: 40, class: "muted-t" }, `${n} elements (click to open)`));
    nodes.append(box);
  } else groups.append(box);
}

function drawElement(c, nodes) {
  const eid = c.id.slice(3);
  const e = board.byId.get(eid);
  const g = svg("g", { class: `element ${e.type}`, "data-element": eid, "data-type": e.type,
                       transform: `translate(${c.x},${c.y})` });
  if (e.type === "pot") { g.classList.add("pot"); g.dataset.pot = e.pot; g.setAttribute("tabindex", "0"); }
  const h = c.height - TOP - BOTTOM(e);           // the symbol's own height
  const sym = svg("g", { transform: `translate(0,${TOP})` }, ...symbol(e, c.width, h));
  g.append(svg("rect", { width: c.width, height: c.height, class: "hit" }), sym);
  const labelX = ["summer", "highgain"].includes(e.type) ? c.width * 0.38
    : e.type === "integrator" ? c.width * 0.45 : c.width / 2;
  if (e.type === "switch") sym.append(svg("text", { x: c.width - 2, y: 9, class: "label small end" }, eid));
  else if (e.type !== "pot") sym.append(svg("text", { x: labelX, y: h / 2 + 4, class: "label" }, eid));
  const entry = { g, h: c.height, w: c.width, type: e.type, last: "",
                  relay: e.type === "switch" ? relayOf(eid) : eid };
  if (AMPS.has(e.type) || e.type === "switch" || e.type === "reference") {
    entry.bar = svg("rect", { x: 0, y: TOP + h + 2, width: 0, height: 4, class: "bar" });
    entry.volts = svg("text", { x: c.width / 2, y: TOP + h + 17, class: "volts" }, "");
    g.append(entry.bar, entry.volts);
  }
  if (e.type === "pot") {
    entry.setting = svg("text", { x: c.width / 2, y: TOP + h + 13, class: "setting" }, "");
    sym.append(svg("text", { x: c.width / 2, y: c.width / 2 + 4, class: "label small" }, e.pot));
    g.append(entry.setting);
  }
  if (e.reset) g.append(svg("text", { x: 2, y: TOP - 1, class: "tiny ic" }, "IC"));
  nodes.append(g);
  live.set(eid, entry);
}

function markSelected() {
  for (const p of ui.host.querySelectorAll(".pot")) {
    p.classList.toggle("selected", p.dataset.pot === st.selectedPot);
  }
}

// ---- live values -----------------------------------------------------------------------
// Volts and pot settings are written at most ten times a second (applyBoard, from the
// console's frame loop); a lamp or a contact changes as its event arrives (applyDiscrete).

function relayState(rid) { return latest.relays[rid] ? "energized" : "released"; }

/** Apply the latest values to the drawing: texts, colours and blades only. */
let lastApplied = 0;
const MIN_GAP_MS = 100;      // numbers a class can read: ten updates a second at most

export function applyBoard(now = false) {
  if (!dirty || !live || ui.view.hidden) return;
  const t0 = performance.now();
  if (!now && t0 - lastApplied < MIN_GAP_MS) return;
  lastApplied = t0;
  dirty = false;
  for (const [eid, n] of live) {
    const e = board.byId.get(eid);
    if (n.volts) {
      let v = latest.volts[eid];
      if (e.type === "reference" && v === undefined) v = Number(e.volts);
      const text = v === undefined ? "—" : `${v.toFixed(2)} V`;
      if (text !== n.last) {
        n.last = text;
        n.volts.textContent = text;
        const f = v === undefined ? 0 : Math.min(1, Math.abs(v) / 50);
        n.bar.setAttribute("width", (f * n.w).toFixed(1));
        n.bar.setAttribute("class", `bar ${v < 0 ? "neg" : "pos"}${f > 0.9 ? " near" : ""}`);
      }
    }
    if (n.setting) {
      const v = st.pots[e.pot];
      const text = v === undefined ? "" : v.toFixed(3);
      if (text !== n.last) { n.last = text; n.setting.textContent = text; }
    }
  }
  for (const p of ui.host.querySelectorAll("g.pot[data-wire] .setting")) {
    const name = p.parentNode.dataset.pot;
    const text = st.pots[name] === undefined ? "—" : st.pots[name].toFixed(3);
    if (p.textContent !== text) p.textContent = text;
  }
  st.boardMs.push(performance.now() - t0);
  if (st.boardMs.length > 500) st.boardMs.shift();
}

/** Overloads (latched red) and relay contacts: applied as their events arrive. */
function applyDiscrete() {
  if (!live) return;
  for (const [eid, n] of live) {
    if (AMPS.has(n.type)) {
      const over = latest.lamps[eid] !== undefined && latest.lamps[eid] !== null;
      if (over !== n.over) { n.over = over; n.g.classList.toggle("over", over); }
    } else if (n.type === "switch" || n.type === "relay") {
      const s = relayState(n.relay);
      if (s !== n.state) {
        n.state = s;
        n.g.dataset.state = s;
        if (n.type === "switch") st.boardLog.push({ t: st.lastT, element: eid, state: s });
      }
    }
  }
  if (st.boardLog.length > 5000) st.boardLog.splice(0, 1000);
}

function relayOf(eid) {
  return board.controls.find((c) => c.kind === "contact" && c.to === eid)?.from;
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

