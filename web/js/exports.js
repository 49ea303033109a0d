// Exports and reports, drawn by the server's renderer, with their progress shown.
//
// The paper goes to the server in volts with each channel's per_volt, so an export shows
// both scales whatever the page shows.  The first export of a server starts its Chromium;
// the page says so instead of seeming to hang.

import { $, channel, on, st, toast } from "./state.js";
import { errorText } from "./connection.js";
import { secondsInWords } from "./units.js";

const ui = {};

export function initExports() {
  Object.assign(ui, { report: $("#report"), link: $("#report-link"), pdf: $("#report-pdf"),
                      progress: $("#progress"), progressText: $("#progress-text"),
                      reportNote: $("#report-note") });
  for (const b of document.querySelectorAll("[data-plot]")) {
    b.addEventListener("click", () => exportPlot(b, b.dataset.plot, b.dataset.fmt));
  }
  ui.report.addEventListener("click", makeReport);
  on("hello", () => { ui.link.hidden = true; ui.pdf.hidden = true; });
}

/** Show work under way: what, and for how long; returns the function that ends it. */
function working(what) {
  const t0 = performance.now();
  ui.progress.hidden = false;
  const tick = () => {
    const s = (performance.now() - t0) / 1000;
    ui.progressText.textContent = `${what()} — ${s.toFixed(0)} s`;
  };
  tick();
  const timer = setInterval(tick, 500);
  return () => { clearInterval(timer); ui.progress.hidden = true; };
}

function seriesOf(c, volts) {
  return { name: c.name, label: c.label, unit: c.unit, per_volt: Math.abs(c.per_volt) || 1,
           volts: Array.from(volts, (v) => (Number.isFinite(v) ? v : null)) };
}

function exportBody(which) {
  const h = st.hello;
  if (which === "xy") {
    const cx = channel($("#xy-x").value), cy = channel($("#xy-y").value);
    return { kind: "xy", title: `${h.patch.title}: ${cy.label} against ${cx.label}`,
             x: seriesOf(cx, st.plotter.x), y: seriesOf(cy, st.plotter.y) };
  }
  const s = st.strip;
  const t0 = s.t.length ? s.t[0] : 0;
  return { kind: "recorder", title: `${h.patch.title}: time recorder`, t: Array.from(s.t),
           channels: s.names.map((n, k) => seriesOf(channel(n), s.v[k])),
           marks: st.relayTimes.filter((x) => x >= t0) };
}

async function exportPlot(button, which, fmt) {
  if (!st.hello) return;
  const body = exportBody(which);
  const n = body.kind === "xy" ? body.x.volts.length : body.t.length;
  if (n < 2) { toast("nothing on the paper yet: press OPERATE first"); return; }
  const first = st.exports === 0;
  button.disabled = true;
  const done = working(() => `rendering the ${which === "xy" ? "plotter" : "recorder"} as ${fmt.toUpperCase()}`
    + (first ? " (the first export starts the server's Chromium: a few seconds more)" : ""));
  try {
    const r = await fetch(`/api/render/${fmt}`, {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
    });
    if (!r.ok) { toast(`export failed: ${await errorText(r)}`, 9000); return; }
    const url = URL.createObjectURL(await r.blob());
    const a = document.createElement("a");
    a.href = url;
    a.download = `${st.hello.patch.id}-${which}.${fmt}`;
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
    st.exports += 1;
  } finally {
    done();
    button.disabled = false;
  }
}

async function makeReport() {
  ui.report.disabled = true;
  ui.link.hidden = true;
  ui.pdf.hidden = true;
  let phase = "asking for a report";
  const done = working(() => phase);
  try {
    const r = await fetch(`/api/sessions/${st.session}/report`,
      { method: "POST", headers: { "X-Session-Token": st.token ?? "" } });
    if (!r.ok) { toast(`report: ${await errorText(r)}`, 9000); return; }
    let job = await r.json();
    const until = job.request?.until_computer_s;
    ui.reportNote.textContent = job.note ?? "";
    phase = `running the patch from RESET with these settings${until ? ` for ${secondsInWords(until)} of computer time` : ""}`;
    while (job.status === "queued" || job.status === "running") {
      phase = job.status === "queued" ? "waiting for a free worker" : phase;
      job = await (await fetch(`/api/runs/${job.id}?wait=2`)).json();
    }
    if (job.status !== "done") { toast(`report: the run ${job.status}: ${job.error ?? ""}`, 9000); return; }
    ui.link.href = job.links.report_html;
    ui.pdf.href = job.links.report_pdf;
    ui.link.hidden = false;
    ui.pdf.hidden = false;
    toast("report ready: open it beside the console");
  } finally {
    done();
    ui.report.disabled = false;
  }
}
