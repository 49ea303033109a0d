// The BEAC console: one session's machine over its websocket (docs/protocol.md).
// No build step and nothing from a CDN: plotly.js comes from /vendor/plotly.min.js, and
// each panel is an ES module of js/ over the shared state in js/state.js.

import { $, on, st, toast } from "./js/state.js";
import { connect, newSession, readHash, send, sendSeen, viewerLink } from "./js/connection.js";
import { initLayout, registerView, relayout } from "./js/layout.js";
import { drawPlotter, initPen, initPlotter, plotterDue, redraw } from "./js/plotter.js";
import { absorbRecorder, drawRecorder, initRecorder, recorderDue } from "./js/recorder.js";
import { initControls } from "./js/controls.js";
import { initPots } from "./js/pots.js";
import { initLamps } from "./js/lamps.js";
import { initExports } from "./js/exports.js";
import { initHelp } from "./js/help.js";
import { applyBoard, initBoard } from "./js/board.js";
import { drawMachine, initMachine } from "./js/machine.js";
import { loadPatches, patchName, showUnknownPatch } from "./js/patches.js";

const ui = { patch: $("#patch"), figure: $("#figure"), description: $("#description"),
             conn: $("#conn"), share: $("#share") };

// One plot is redrawn per animation frame, in turn, so that a frame stays short: the pen
// at most 20 times a second and the strip chart 10 times (each redraw costs 15–30 ms).
const MIN_GAP_MS = { xy: 50, recorder: 100 };
const lastDrawn = { xy: 0, recorder: 0 };
let turn = 0;

// the last 200 redraw times of each plot, ms (bench/console.py reads them)
st.drawMs = { xy: [], recorder: [] };
function timed(which, t0) {
  const a = st.drawMs[which];
  a.push(performance.now() - t0);
  if (a.length > 200) a.shift();
}

function frame() {
  if (st.hello) {
    const now = performance.now();
    const xyDue = plotterDue() && now - lastDrawn.xy >= MIN_GAP_MS.xy;
    const recHidden = $("#view-recorder").hidden;
    const recDue = recorderDue() && now - lastDrawn.recorder >= MIN_GAP_MS.recorder && !recHidden;
    if (recHidden) absorbRecorder();     // the record goes on behind the board
    turn ^= 1;
    if (xyDue && (turn === 0 || !recDue)) {
      drawPlotter();
      lastDrawn.xy = now;
      timed("xy", now);
      sendSeen();          // at max speed the server waits for pages that fall behind
    } else if (recDue) {
      drawRecorder();
      lastDrawn.recorder = now;
      timed("recorder", now);
      sendSeen();
    }
  }
  applyBoard();            // texts and colours only: the layout was done once per patch
  drawMachine(performance.now());
  requestAnimationFrame(frame);
}

function onHello(h) {
  // after every panel has built its controls for this patch: a viewer can only watch
  for (const e of document.querySelectorAll(".control")) e.disabled = !st.controller;
  ui.patch.value = h.patch.id;
  ui.figure.textContent = h.patch.figure && /^\d/.test(h.patch.figure)
    ? `Fig. ${h.patch.figure}` : (h.patch.figure ? h.patch.figure : "");
  ui.description.textContent = h.patch.description;
  document.title = `${patchName(h.patch)} — BEAC console`;
  const link = viewerLink();
  ui.share.href = link;
  ui.share.textContent = link;
  relayout();
}

async function startFresh(name) {
  await newSession(name);
  connect(() => startFresh(name));
}

async function features() {
  try {
    const f = await (await fetch("/api/features")).json();
    const off = Object.entries(f.features ?? {}).filter(([, v]) => !v.on);
    if (off.length) {
      const note = $("#features");
      note.textContent = off.map(([, v]) => v.message).join(" ");
      note.hidden = false;
    }
  } catch { /* an older server: nothing to say */ }
}

async function main() {
  initLayout();
  registerView("stage", { id: "recorder", title: "Time recorder", element: $("#view-recorder"),
                          help: "the strip chart: each channel against computer time" });
  initBoard();
  for (const [id, title, help] of [
    ["pots", "Pots", "every coefficient pot of the patch"],
    ["params", "Parameters", "the physical data the pots are worked out from"],
    ["lamps", "Lamps & meter", "every overload lamp, and the meter on any amplifier"],
    ["errors", "Hardware errors", "switch on the imperfections of the 1959 elements"],
    ["share", "Share & report", "the viewer link for the class, and the run's report"],
    ["guide", "How to read this", "what each part of the screen shows"]]) {
    registerView("drawer", { id, title, element: $(`#view-${id}`), help });
  }
  initMachine();           // after the drawer's own tabs: Pots stays the first
  initHelp();
  initPlotter();
  initPen();
  initRecorder();
  initControls();
  initPots();
  initLamps();
  initExports();
  on("hello", onHello);
  on("connection", ({ text, cls }) => { ui.conn.textContent = text; ui.conn.className = `badge ${cls}`; });
  on("notice", (text) => toast(text));
  on("error", (m) => { if (!st.pending.has(m.id)) toast(m.field ? `${m.field}: ${m.message}` : m.message, 8000); });
  ui.patch.addEventListener("change", () => send({ type: "patch", patch: ui.patch.value }));
  const patches = await loadPatches(ui.patch);
  features();
  const h = readHash();
  requestAnimationFrame(frame);
  if (h.session) {
    Object.assign(st, { session: h.session, token: h.token, viewer: h.viewer });
    connect(() => startFresh(new URLSearchParams(location.search).get("patch") || "pescara"));
    return;
  }
  const wanted = new URLSearchParams(location.search).get("patch") || "pescara";
  if (!patches.some((p) => p.id === wanted)) {
    showUnknownPatch(wanted, patches);
    return;
  }
  await startFresh(wanted);
}

window.beacConsole.redraw = redraw;
main().catch((err) => toast(`could not start the console: ${err.message ?? err}`, 15000));
