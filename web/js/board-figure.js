// The patch board as a figure: a board description and the values of one moment (the end
// of a run: volts, pot settings, lamps, relays) drawn with the console's own drawing
// (board-draw.js) and layout (elkjs), then made static and self-contained: the console's
// board styles copied into each SVG, hidden parts (the blade not in use) removed.
//
// Input: the JSON {board, values} in <script id="board-input" type="application/json">
// (what the report's renderer writes into a copy of board-figure.html, with elkjs as a
// script of the page: nothing is loaded later, so a headless dump of the page waits for
// all of it), else ?patch=ID (the board from the server with the patch's own pot settings,
// no volts; elkjs from /vendor).
// Output: the SVGs in #figures, and #out holding JSON {figures: [{svg, folded, opened,
// width, height}]} or {error}; body[data-state] becomes "done" or "error".
//
// One figure shows the board as the console first draws it (the patch's [board] folding
// hints); each sub-circuit folded there gets a figure of its own with it drawn open.

import { applyDiscrete, applyValues, buildGraph, defaultFolded, indexBoard,
         renderBoard } from "./board-draw.js";

const params = new URLSearchParams(location.search);

function loadScript(src) {
  return new Promise((resolve, reject) => {
    const s = document.createElement("script");
    s.src = src;
    s.onload = resolve;
    s.onerror = () => reject(new Error(`the layout engine elkjs could not be loaded from ${src}`));
    document.head.append(s);
  });
}

async function input() {
  const given = document.getElementById("board-input");
  if (given) return JSON.parse(given.textContent);
  const id = params.get("patch");
  if (!id) throw new Error("no board given: ?data=URL or ?patch=ID");
  const r = await fetch(`/api/board/${encodeURIComponent(id)}`);
  if (!r.ok) throw new Error(`no board for ${id}: ${r.status}`);
  const board = await r.json();
  // no run: the pots at the patch's own settings, no volts
  return { board, values: { pots: Object.fromEntries(board.pots.map((p) => [p.name, p.setting])) } };
}

/** The folded sets drawn: the console's first view, then each folded group opened. */
export function figureViews(board) {
  const first = defaultFolded(board);
  const views = [{ collapsed: first, opened: null }];
  const ancestors = (gid) => {
    const out = [];
    for (let g = board.groupById.get(gid)?.parent; g; g = board.groupById.get(g)?.parent) out.push(g);
    return out;
  };
  for (const gid of [...first].sort()) {
    if (!board.groupById.has(gid)) continue;
    const c = new Set(first);
    c.delete(gid);
    for (const a of ancestors(gid)) c.delete(a);
    views.push({ collapsed: c, opened: gid });
  }
  return views;
}

// the console's rules for the board, with its colours resolved, for the SVG's own <style>
function boardCss(id) {
  const root = getComputedStyle(document.documentElement);
  const rules = [];
  for (const sheet of document.styleSheets) {
    let list;
    try { list = sheet.cssRules; } catch { continue; }
    for (const r of list) {
      const sel = r.selectorText;
      if (!sel || !sel.includes("#board-svg") || sel.includes(":hover") || sel.trim() === "#board-svg") continue;
      rules.push(r.cssText.replace(/var\((--[\w-]+)\)/g, (_, v) => root.getPropertyValue(v).trim())
        .replaceAll("#board-svg", `#${id}`));
    }
  }
  rules.push(`#${id} { font-family: 'DejaVu Sans', Arial, sans-serif; background: #fffdf7; }`);
  return rules.join("\n");
}

// a figure on paper: nothing to click, nothing hidden left in it
function makeStatic(svgEl, id) {
  for (const e of [...svgEl.querySelectorAll("*")]) {
    if (e.isConnected && getComputedStyle(e).display === "none") e.remove();
  }
  for (const e of svgEl.querySelectorAll("[tabindex]")) e.removeAttribute("tabindex");
  for (const g of svgEl.querySelectorAll("g.group.folded")) {
    const t = g.querySelector(".muted-t");
    if (t) t.textContent = t.textContent.replace(/^1 elements/, "1 element").replace(" (click to open)", ", drawn open below");
  }
  svgEl.setAttribute("id", id);
  svgEl.setAttribute("xmlns", "http://www.w3.org/2000/svg");
  const [, , w, h] = svgEl.getAttribute("viewBox").split(" ").map(Number);
  svgEl.setAttribute("width", String(Math.ceil(w)));
  svgEl.setAttribute("height", String(Math.ceil(h)));
  const style = document.createElementNS("http://www.w3.org/2000/svg", "style");
  style.textContent = boardCss(id);
  svgEl.prepend(style);
  return { w, h };
}

async function main() {
  const { board: b, values = {} } = await input();
  const board = indexBoard(b);
  if (typeof window.ELK === "undefined") await loadScript("/vendor/elk.bundled.js");
  const elk = new window.ELK();
  const host = document.getElementById("figures");
  const figures = [];
  const views = figureViews(board);
  for (const [i, v] of views.entries()) {
    const out = await elk.layout(buildGraph(board, v.collapsed));
    // drawn under the console's id, so that console.css styles it while it is made static
    const drawing = renderBoard(board, out, v.collapsed, { id: "board-svg" });
    applyValues(board, drawing, values);
    applyDiscrete(drawing, values);
    const div = document.createElement("div");
    div.className = "figure";
    div.append(drawing.root);
    host.append(div);
    const { w, h } = makeStatic(drawing.root, `board-fig-${i}`);
    figures.push({ svg: new XMLSerializer().serializeToString(drawing.root), width: w, height: h,
                   folded: [...v.collapsed].sort(), opened: v.opened,
                   opened_title: v.opened ? board.groupById.get(v.opened).title : null });
  }
  return figures;
}

const out = document.getElementById("out");
window.addEventListener("error", (ev) => {
  out.textContent = JSON.stringify({ error: String(ev.message) });
  document.body.dataset.state = "error";
});
main().then((figures) => {
  out.textContent = JSON.stringify({ figures });
  document.body.dataset.state = "done";
}, (err) => {
  out.textContent = JSON.stringify({ error: String(err?.message ?? err) });
  document.body.dataset.state = "error";
});
