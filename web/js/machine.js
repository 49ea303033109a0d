// The machine: the physical system the patch models, drawn moving with the same samples.
//
// What is drawn is declared by the patch's [machine] table (docs/patch-format.md): a
// drawing ("free_piston", "mass_spring", "cylinder") and the channels that move its parts,
// with the relays that open its ports and burn its fuel.  The drawing plays the stream
// back smoothly: each animation frame shows the computer time the chosen speed has
// reached, interpolated between samples, so it does not stutter when samples arrive in
// chunks.  Only transforms, widths and fills change per frame.

import { el, on, st } from "./state.js";
import { registerView } from "./layout.js";

const SVG = "http://www.w3.org/2000/svg";
const KEEP = 4000;               // samples kept for play-back
const ROD = 40;                  // px from the engine piston to the compressor-bounce piston

const ui = {};
let spec = null;                 // the patch's [machine] table
let parts = null;                // what the frame changes
const buf = { t: [], v: {} };    // the samples of the declared channels
let relayLog = [];               // [{t, element, on}] from the stream's events
let limitLog = [];               // [{t, element, kind}]: a limiter engaging or letting go
let shown = null;                // computer time on the drawing
let lastWall = 0;
const scales = {};               // pressure channel -> largest value seen (shading)
st.machineLog = [];              // each frame drawn: {t, px, port, burn, valve} (tests, bench)
st.relayEvents = relayLog;
st.limitEvents = limitLog;
const LIMIT_KINDS = new Set(["limit_hi", "limit_lo", "limit_release"]);

function svg(tag, attrs = {}, ...children) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  e.append(...children);
  return e;
}

export function initMachine() {
  const view = el("div", { id: "view-machine", className: "view machineview" },
    el("p", { id: "machine-note", className: "muted small" }, ""),
    el("div", { id: "machine", role: "img", "aria-label": "the machine, moving" }));
  // in the side drawer, so that the board (or the recorder) and the machine show together
  registerView("drawer", { id: "machine", title: "The machine", element: view,
                           help: "the physical system the patch models, moving with the computation" });
  Object.assign(ui, { view, host: view.querySelector("#machine"), note: view.querySelector("#machine-note") });
  on("hello", (h) => { spec = null; parts = null; load(h); });
  on("samples", onSamples);
  on("events", (events) => {
    for (const e of events) {
      if (e.kind === "relay") relayLog.push({ t: e.t, element: e.element, on: e.value === 1 });
      else if (LIMIT_KINDS.has(e.kind)) limitLog.push({ t: e.t, element: e.element, kind: e.kind });
    }
    if (relayLog.length > 4000) relayLog.splice(0, relayLog.length - 4000);
    if (limitLog.length > 4000) limitLog.splice(0, limitLog.length - 4000);
  });
  on("state", (s) => { st.machineRelays = s.relays; });
  on("fresh-paper", () => { buf.t = []; for (const k in buf.v) buf.v[k] = []; shown = null; relayLog.length = 0; limitLog.length = 0; });
  on("layout", () => { if (spec) build(); });
  // one user unit stays one pixel: the drawing is built again whenever its box changes
  // (a note appears above, the drawer opens); between the two the SVG scales to fit
  let seen = "";
  new ResizeObserver(() => {
    const key = `${ui.host.clientWidth}x${ui.host.clientHeight}`;
    if (key === seen || !spec || ui.view.hidden) return;
    seen = key;
    build();
  }).observe(ui.host);
}

async function load(h) {
  const r = await fetch(`/api/board/${encodeURIComponent(h.patch.id)}`);
  if (!r.ok) return;
  const b = await r.json();
  if (st.hello?.patch.id !== b.id) return;
  spec = b.machine && Object.keys(b.machine).length ? b.machine : null;
  buf.t = [];
  buf.v = {};
  relayLog.length = 0;
  limitLog.length = 0;
  shown = null;
  if (!spec) {
    ui.note.textContent = "This patch models no physical machine of its own: see the patch board.";
    ui.host.replaceChildren();
    return;
  }
  for (const key of channelKeys()) buf.v[key] = [];
  ui.note.textContent = spec.caption ?? "";
  build();
}

function channelKeys() {
  return ["x", "P_E", "P_C", "P_b", "P", "y", "z"].filter((k) => typeof spec[k] === "string");
}

function onSamples({ t0, dt, n, c, vals }) {
  if (!spec || !st.hello) return;
  const idx = {};
  for (const key of channelKeys()) {
    const ch = st.hello.channels.find((q) => q.name === spec[key]);
    if (ch) idx[key] = ch;
  }
  for (let i = 0; i < n; i++) {
    buf.t.push(t0 + i * dt);
    for (const [key, ch] of Object.entries(idx)) buf.v[key].push(vals[i * c + ch.index] * ch.per_volt);
  }
  if (buf.t.length > KEEP) {
    const cut = buf.t.length - KEEP;
    buf.t.splice(0, cut);
    for (const k in buf.v) buf.v[k].splice(0, cut);
  }
}

// ---- the drawings ------------------------------------------------------------------------

function build() {
  const w = Math.max(300, ui.host.clientWidth), h = Math.max(200, ui.host.clientHeight);
  const root = svg("svg", { id: "machine-svg", viewBox: `0 0 ${w} ${h}` });
  ui.host.replaceChildren(root);
  parts = { root, w, h };
  if (spec.drawing === "free_piston") buildFreePiston(root, w, h);
  else if (spec.drawing === "mass_spring") buildMassSpring(root, w, h);
  else buildCylinder(root, w, h);
}

function mapping(w, left, right) {
  // x (the channel's unit) -> px: the declared range fills [left, right]
  const [lo, hi] = spec.range ?? [0, 24];
  const scale = (right - left) / (hi - lo);
  return { origin: left - lo * scale, scale };
}

function buildFreePiston(root, w, h) {
  // opposed pistons: the engine cylinder in the middle, each piston carrying a compressor
  // piston and a bounce piston outboard; the right half is to scale in x, the left mirrors it
  const cx = w / 2, cy = h / 2;
  // to scale: the bounce chamber's far wall (x + z = b from the centre) stays on screen
  const m = mapping(w, cx, w - 26 - ROD);
  const px = (x) => m.origin + m.scale * x;
  const half = (side) => {
    const g = svg("g", { transform: side < 0 ? `translate(${2 * cx},0) scale(-1,1)` : "" });
    const engineH = h * 0.18, compH = h * 0.62, bounceH = h * 0.42;
    const parts_ = {
      engine: svg("rect", { x: cx, y: cy - engineH / 2, height: engineH, width: 0, class: "chamber engine" }),
      comp: svg("rect", { y: cy - compH / 2, height: compH, width: 0, class: "chamber comp" }),
      bounce: svg("rect", { y: cy - bounceH / 2, height: bounceH, width: 0, class: "chamber bounce" }),
      piston: svg("g", { class: "piston" },
        svg("rect", { x: -6, y: -engineH / 2, width: 12, height: engineH, class: "metal" }),
        svg("rect", { x: 6, y: -4, width: ROD, height: 8, class: "metal" }),
        svg("rect", { x: ROD, y: -compH / 2, width: 10, height: compH, class: "metal" })),
    };
    // ports in the engine cylinder wall from x_p outwards; drawn open while the patch's
    // port relay says so
    const xp = spec.ports?.at ?? null;
    if (xp !== null) {
      parts_.port = svg("rect", { x: px(xp), y: cy - engineH / 2 - 7, width: Math.max(4, px(spec.range?.[1] ?? 24) - px(xp)) * 0.25,
                                  height: 6, class: "port" });
      g.append(parts_.port);
    }
    // the fixed walls: the compressor's inner head (x + c = y from it, at −c from the
    // centre plus the rod) and the bounce cylinder's end (at b from the centre plus the rod)
    const yHead = px(-(spec.c ?? 1.24)) + ROD, zEnd = px(spec.b ?? 21.14) + ROD;
    g.append(parts_.comp, parts_.bounce, parts_.engine, parts_.piston,
             svg("line", { x1: cx, y1: cy - engineH / 2, x2: yHead, y2: cy - engineH / 2, class: "wall" }),
             svg("line", { x1: cx, y1: cy + engineH / 2, x2: yHead, y2: cy + engineH / 2, class: "wall" }),
             svg("rect", { x: yHead - 5, y: cy - compH / 2, width: 5, height: compH / 2 - engineH / 2, class: "metal" }),
             svg("rect", { x: yHead - 5, y: cy + engineH / 2, width: 5, height: compH / 2 - engineH / 2, class: "metal" }),
             svg("rect", { x: zEnd, y: cy - compH / 2, width: 6, height: compH, class: "metal" }));
    // the compressor's valves in its head: intake above, delivery below, drawn open while
    // the patch's pressure limiter holds P_C at the intake or the delivery pressure
    if (spec.valves) {
      const vh = Math.max(8, compH / 2 - engineH / 2 - 16);
      parts_.intake = svg("rect", { x: yHead - 9, y: cy - compH / 2 + 6, width: 4, height: vh, class: "valve" });
      parts_.delivery = svg("rect", { x: yHead - 9, y: cy + compH / 2 - 6 - vh, width: 4, height: vh, class: "valve" });
      g.append(parts_.intake, parts_.delivery);
      if (side > 0) {
        g.append(svg("text", { x: yHead - 12, y: cy - compH / 2 - 6, class: "mlabel end" }, "intake"),
                 svg("text", { x: yHead - 12, y: cy + compH / 2 + 16, class: "mlabel end" }, "delivery"));
      }
    }
    if (side > 0) {
      g.append(svg("text", { x: cx + 6, y: cy + engineH / 2 + 14, class: "mlabel start" }, "engine"),
               svg("text", { x: yHead + 4, y: cy - compH / 2 - 6, class: "mlabel start" }, "compressor"),
               svg("text", { x: zEnd - 4, y: cy + compH / 2 + 16, class: "mlabel end" }, "bounce"));
    }
    root.append(g);
    return parts_;
  };
  parts.right = half(1);
  parts.left = half(-1);
  parts.fuel = svg("path", { d: `M${cx} ${cy} l-10 -12 h20 z M${cx} ${cy} l-10 12 h20 z`, class: "fuel" });
  root.append(parts.fuel, svg("text", { x: cx, y: 18, class: "mtitle" },
                              "opposed pistons: they fly apart on the power stroke"));
  Object.assign(parts, { px, m, cy });
  root.dataset.origin = String(m.origin);
  root.dataset.scale = String(m.scale);
}

function buildMassSpring(root, w, h) {
  const cy = h / 2;
  const m = mapping(w, w * 0.3, w * 0.9);
  const px = (x) => m.origin + m.scale * x;
  parts.spring = svg("path", { class: "spring" });
  // the dashpot below the spring: a cylinder on the wall, its plunger on the mass
  const lo = px((spec.range ?? [-1.5, 1.5])[0]) - 110, hi = px((spec.range ?? [-1.5, 1.5])[1]) - 110;
  parts.damper = svg("g", { class: "damper" },
    svg("path", { d: `M24 ${cy + 52} H${Math.max(40, lo - 10)} M${Math.max(40, lo - 10)} ${cy + 40} V${cy + 64} H${hi + 14} M${Math.max(40, lo - 10)} ${cy + 40} H${hi + 14}`, class: "spring" }));
  parts.plunger = svg("path", { class: "spring" });
  parts.mass = svg("g", { class: "piston" },
    svg("rect", { x: -30, y: -30, width: 60, height: 60, class: "metal" }),
    svg("text", { x: 0, y: 5, class: "mtitle" }, "m"));
  root.append(svg("rect", { x: 12, y: cy - 70, width: 12, height: 140, class: "metal" }), parts.spring,
              parts.damper, parts.plunger, parts.mass,
              svg("line", { x1: px(0), y1: cy - 60, x2: px(0), y2: cy + 60, class: "zero" }),
              svg("text", { x: w / 2, y: 18, class: "mtitle" }, "the mass on its spring and damper: ξ = 0 dashed"));
  Object.assign(parts, { px, m, cy });
  root.dataset.origin = String(m.origin);
  root.dataset.scale = String(m.scale);
}

function buildCylinder(root, w, h) {
  const cy = h / 2;
  const m = mapping(w, 40, w - 40);
  const px = (x) => m.origin + m.scale * x;
  const H = h * 0.4;
  parts.chamber = svg("rect", { x: px(0), y: cy - H / 2, height: H, width: 0, class: "chamber engine" });
  parts.piston = svg("g", { class: "piston" }, svg("rect", { x: 0, y: -H / 2, width: 14, height: H, class: "metal" }),
                     svg("rect", { x: 14, y: -5, width: 60, height: 10, class: "metal" }));
  root.append(svg("rect", { x: px(0) - 10, y: cy - H / 2 - 6, width: 10, height: H + 12, class: "metal" }),
              svg("line", { x1: px(0), y1: cy - H / 2, x2: w - 20, y2: cy - H / 2, class: "wall" }),
              svg("line", { x1: px(0), y1: cy + H / 2, x2: w - 20, y2: cy + H / 2, class: "wall" }),
              parts.chamber, parts.piston);
  Object.assign(parts, { px, m, cy });
  root.dataset.origin = String(m.origin);
  root.dataset.scale = String(m.scale);
}

// ---- each frame --------------------------------------------------------------------------

function at(key, t) {
  const ts = buf.t, vs = buf.v[key];
  if (!vs || !vs.length) return undefined;
  let lo = 0, hi = ts.length - 1;
  if (t <= ts[0]) return vs[0];
  if (t >= ts[hi]) return vs[hi];
  while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (ts[mid] <= t) lo = mid; else hi = mid; }
  const f = (t - ts[lo]) / (ts[hi] - ts[lo]);
  return vs[lo] + f * (vs[hi] - vs[lo]);
}

/** A relay's state at computer time t: the last switching before t says; before its
 * first switching it was the other way; never switched, it is as the state message says. */
function relayAt(rid, t) {
  let state = null, next = null;
  for (const e of relayLog) {
    if (e.element !== rid) continue;
    if (e.t <= t) state = e.on;
    else { next = e.on; break; }
  }
  if (state !== null) return state;
  if (next !== null) return !next;
  return !!st.machineRelays?.[rid];
}

/** A limiter's engagement at computer time t ("limit_hi", "limit_lo" or null): the last of
 * its events before t says; before its first event it was free. */
function limiterAt(eid, t) {
  let kind = null;
  for (const e of limitLog) {
    if (e.element !== eid) continue;
    if (e.t > t) break;
    kind = e.kind === "limit_release" ? null : e.kind;
  }
  return kind;
}

function shade(key, v) {
  if (v === undefined) return "rgba(0,0,0,0.05)";
  scales[key] = Math.max(scales[key] ?? 1e-9, Math.abs(v));
  const f = Math.min(1, Math.abs(v) / scales[key]);
  return `rgba(208, 59, 42, ${(0.08 + 0.75 * f).toFixed(3)})`;
}

/** Draw the machine at the computer time the chosen speed has reached. */
export function drawMachine(now) {
  if (!spec || !parts || ui.view.hidden || !buf.t.length) { lastWall = now; return; }
  const end = buf.t[buf.t.length - 1];
  const speed = st.mode === "OPERATE" ? (Number(st.speed) || 1) : 0;
  if (shown === null || shown > end || end - shown > 0.5 * (speed || 1) + 5 * (buf.t[1] - buf.t[0] || 0)) shown = end;
  else shown = Math.min(end, shown + speed * (now - lastWall) / 1000);
  if (st.mode !== "OPERATE") shown = end;
  lastWall = now;
  const t = shown;
  const x = at("x", t);
  if (x === undefined) return;
  const px = parts.px(x);
  let port = null, burn = null, valve = null;
  if (spec.drawing === "free_piston") {
    const y = at("y", t), z = at("z", t);
    const s = parts.m.scale;
    for (const side of [parts.right, parts.left]) {
      side.piston.setAttribute("transform", `translate(${px.toFixed(2)},${parts.cy})`);
      side.engine.setAttribute("width", Math.max(0, px - parts.w / 2).toFixed(2));
      side.engine.style.fill = shade("P_E", at("P_E", t));
      // the compressor chamber's length is y, the bounce chamber's z, both to scale
      // (their far walls then stand still, as the machine's do)
      const face = px + ROD;
      side.comp.setAttribute("x", (face - Math.max(0, y ?? 0) * s).toFixed(2));
      side.comp.setAttribute("width", (Math.max(0, y ?? 0) * s).toFixed(2));
      side.comp.style.fill = shade("P_C", at("P_C", t));
      side.bounce.setAttribute("x", (face + 10).toFixed(2));
      side.bounce.setAttribute("width", (Math.max(0, (z ?? 0) * s - 10)).toFixed(2));
      side.bounce.style.fill = shade("P_b", at("P_b", t));
      if (side.port && spec.ports?.relay) {
        port = relayAt(spec.ports.relay, t) === ((spec.ports.open ?? "energized") === "energized");
        side.port.classList.toggle("open", port);
      }
    }
    if (spec.valves) {
      const held = limiterAt(spec.valves.element, t);
      valve = held === spec.valves.intake ? "intake" : held === spec.valves.delivery ? "delivery" : null;
      for (const side of [parts.right, parts.left]) {
        side.intake.classList.toggle("open", valve === "intake");
        side.delivery.classList.toggle("open", valve === "delivery");
      }
    }
    if (spec.burn) {
      burn = Object.entries(spec.burn).every(([rid, want]) => relayAt(rid, t) === (want === "energized"));
      parts.fuel.classList.toggle("on", burn);
    }
  } else if (spec.drawing === "mass_spring") {
    parts.mass.setAttribute("transform", `translate(${px.toFixed(2)},${parts.cy})`);
    const x0 = 24, x1 = px - 30, n = 12, cy = parts.cy;
    let d = `M${x0} ${cy}`;
    for (let i = 1; i <= n; i++) d += ` L${(x0 + (x1 - x0) * (i - 0.5) / n).toFixed(1)} ${cy + (i % 2 ? -12 : 12)}`;
    d += ` L${x1.toFixed(1)} ${cy}`;
    parts.spring.setAttribute("d", d);
    const head = px - 110;
    parts.plunger.setAttribute("d", `M${(px - 30).toFixed(1)} ${cy + 22} V${cy + 52} H${head.toFixed(1)} M${head.toFixed(1)} ${cy + 43} V${cy + 61}`);
  } else {
    parts.piston.setAttribute("transform", `translate(${px.toFixed(2)},${parts.cy})`);
    parts.chamber.setAttribute("width", Math.max(0, px - parts.px(0)).toFixed(2));
    parts.chamber.style.fill = shade("P", at("P", t));
  }
  st.machineLog.push({ t, px, port, burn, valve });
  if (st.machineLog.length > 2000) st.machineLog.splice(0, 500);
}
