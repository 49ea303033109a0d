// The patch board's drawing: a board description (GET /api/board/{id}) as a graph for
// elkjs, and a laid-out graph as an SVG element with the thesis's computing-element
// symbols; then the values of a moment written onto it (volts, pot settings, overloads,
// relay contacts).  Nothing here reads the console's state or the page's ids: the live
// console (board.js) and the report's static figure (board-figure.js) both draw with it.
//
// values = { volts: {element: V}, relays: {relay: bool}, lamps: {element: t | null},
//            pots: {name: setting} }

const SVG = "http://www.w3.org/2000/svg";
export const AMPS = new Set(["summer", "integrator", "highgain", "multiplier", "divider", "funcgen"]);
export const SIZE = { summer: [60, 50], integrator: [70, 50], highgain: [60, 50], multiplier: [52, 52],
                      divider: [52, 52], funcgen: [60, 44], reference: [58, 30], relay: [46, 34],
                      switch: [64, 50], pot: [34, 34], group: [150, 60] };

const TOP = 10;                                      // room for a limiter's diodes, the IC mark
const BOTTOM = (e) => (e.type === "relay" ? 4 : 20); // room for the volts under the symbol

export function svg(tag, attrs = {}, ...children) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  e.append(...children.filter((c) => c !== null && c !== undefined));
  return e;
}

/** The board's look-up tables (elements and groups by id), made once per description. */
export function indexBoard(board) {
  if (!board.byId) {
    board.byId = new Map(board.elements.map((e) => [e.id, e]));
    board.groupById = new Map(board.groups.map((g) => [g.id, g]));
  }
  return board;
}

/** The sub-circuits a patch opens folded: its [board] folded = [...], else all of a large
 * patch's outermost ones (as the thesis draws Fig. 27). */
export function defaultFolded(board) {
  const top = board.groups.filter((g) => !g.parent).map((g) => g.id);
  return new Set(board.hints?.folded ?? (board.elements.length > 24 ? top : []));
}

/** The outermost folded group holding the element, or null. */
export function groupOf(board, collapsed, eid) {
  indexBoard(board);
  const e = board.byId.get(eid);
  let g = e?.group ?? null;
  let shown = null;
  while (g) {
    if (collapsed.has(g)) shown = g;
    g = board.groupById.get(g)?.parent ?? null;
  }
  return shown;
}

// ---- the graph for elkjs --------------------------------------------------------------

/** The ELK graph of the board with the groups in ``collapsed`` folded into one box each. */
export function buildGraph(board, collapsed) {
  indexBoard(board);
  const nodeFor = (eid) => {
    const g = groupOf(board, collapsed, eid);
    return g ? `grp:${g}` : `el:${eid}`;
  };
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
    const shown = groupOf(board, collapsed, e.id);
    if (shown) {
      if (!collapsedNodes.has(shown)) {
        collapsedNodes.add(shown);
        const g = board.groupById.get(shown);
        const host = g.parent && !collapsed.has(g.parent) ? groupNode(g.parent) : root;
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


/** The laid-out graph ``out`` (elk.layout of buildGraph) drawn as an SVG element.
 * Returns the drawing: {root, live, wirePots}; live maps an element's id to what the
 * values change on it, wirePots lists the settings' texts of the pots on wires. */
export function renderBoard(board, out, collapsed, { id = "board-svg" } = {}) {
  indexBoard(board);
  const live = new Map();
  const wirePots = [];
  const root = svg("svg", { id, viewBox: `0 0 ${out.width} ${out.height}`,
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
      if (c.id.startsWith("grp:")) drawGroup(board, collapsed, c, groups, nodes);
      else if (c.id.startsWith("el:")) drawElement(board, c, nodes, live);
      else if (c.id.startsWith("pot:")) {
        const w = board.wires[Number(c.id.slice(4))];
        const g = potCircle(w.pot, SIZE.pot[0]);
        g.setAttribute("transform", `translate(${c.x},${c.y})`);
        g.dataset.wire = c.id.slice(4);
        nodes.append(g);
        wirePots.push({ name: w.pot, text: g.querySelector(".setting") });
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
    if (!n) continue;
    // the earth mark drawn, not a character (⏚ is in few fonts: DejaVu has none)
    const y = n.h - BOTTOM(gr) + 2;
    n.g.append(svg("path", { d: `M1 ${y - 7} h9 M2.5 ${y - 4} h6 M4 ${y - 1} h3 M5.5 ${y - 7} v-4`,
                             class: "glyph ground" }));
  }
  return { root, live, wirePots };
}

function drawGroup(board, collapsed, c, groups, nodes) {
  const gid = c.id.slice(4);
  const g = board.groupById.get(gid);
  const folded = collapsed.has(gid);
  const box = svg("g", { class: `group${folded ? " folded" : ""}`, "data-group": gid,
                         transform: `translate(${c.x},${c.y})` },
    svg("rect", { width: c.width, height: c.height, rx: 6, class: "gbox" }),
    svg("text", { x: 8, y: 18, class: "gtitle" }, `${folded ? "▸" : "▾"} ${g.title}`));
  if (folded) {
    const n = board.elements.filter((e) => groupOf(board, collapsed, e.id) === gid).length;
    box.append(svg("text", { x: 8, y: 40, class: "muted-t" }, `${n} elements (click to open)`));
    nodes.append(box);
  } else groups.append(box);
}

function drawElement(board, c, nodes, live) {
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
                  relay: e.type === "switch" ? relayOf(board, eid) : eid };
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

function relayOf(board, eid) {
  return board.controls.find((c) => c.kind === "contact" && c.to === eid)?.from;
}

// ---- values ------------------------------------------------------------------------------

/** Volts (a number and a bar under each amplifier) and pot settings: texts and widths only. */
export function applyValues(board, drawing, values) {
  const volts = values.volts ?? {};
  const pots = values.pots ?? {};
  for (const [eid, n] of drawing.live) {
    const e = board.byId.get(eid);
    if (n.volts) {
      let v = volts[eid];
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
      const v = pots[e.pot];
      const text = v === undefined ? "" : v.toFixed(3);
      if (text !== n.last) { n.last = text; n.setting.textContent = text; }
    }
  }
  for (const p of drawing.wirePots) {
    const text = pots[p.name] === undefined ? "—" : pots[p.name].toFixed(3);
    if (p.text.textContent !== text) p.text.textContent = text;
  }
}

/** Overloads (an amplifier whose lamp is lit, red) and relay contacts (the blade on the
 * energized or the released terminal).  Returns the contacts whose drawing changed. */
export function applyDiscrete(drawing, values) {
  const lamps = values.lamps ?? {};
  const relays = values.relays ?? {};
  const changed = [];
  for (const [eid, n] of drawing.live) {
    if (AMPS.has(n.type)) {
      const over = lamps[eid] !== undefined && lamps[eid] !== null;
      if (over !== n.over) { n.over = over; n.g.classList.toggle("over", over); }
    } else if (n.type === "switch" || n.type === "relay") {
      const s = relays[n.relay] ? "energized" : "released";
      if (s !== n.state) {
        n.state = s;
        n.g.dataset.state = s;
        changed.push({ element: eid, type: n.type, state: s });
      }
    }
  }
  return changed;
}
