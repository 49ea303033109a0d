// Relay and overload lamps, and the meter.
//
// An overload lamp latches: it lights when its amplifier passes 50 V and stays lit until
// RESET, as on the BEAC.  The control bar names the lit ones with the time they lit, in
// words, and the patch's own note on why (`[plot.notes]` in the patch file).

import { $, el, on, st } from "./state.js";
import { whenInWords } from "./units.js";

const ui = {};

export function initLamps() {
  Object.assign(ui, { relays: $("#relay-lamps"), overloads: $("#overload-lamps"),
                      lit: $("#lit-lamps"), note: $("#overload-note"),
                      meterAmp: $("#meter-amp"), meter: $("#meter") });
  on("hello", build);
  on("state", onState);
  on("events", onEvents);
  on("fresh-paper", () => showLit({}));
}

function note(amp) {
  return st.hello?.plot?.notes?.[amp] ?? "";
}

function build(h) {
  ui.relays.replaceChildren(...(h.relays.length ? h.relays.map((r) => {
    const s = el("span", { className: "lamp relay", id: `relay-${r}`,
                           title: `relay ${r}: lit while energized (its contacts moved over), dark while released` }, r);
    s.setAttribute("aria-label", `relay ${r} released`);
    return s;
  }) : [el("span", { className: "muted" }, "none in this patch")]));
  ui.overloads.replaceChildren(...h.amplifiers.map((a) => el("span", {
    className: "lamp overload", dataset: { amp: a }, title: `${a}: in range (within ±50 V)` }, a)));
  const keep = ui.meterAmp.value;
  ui.meterAmp.replaceChildren(...h.amplifiers.map((a) => new Option(a, a)));
  ui.meterAmp.value = h.amplifiers.includes(keep) ? keep : (h.plot?.meter ?? h.amplifiers[0]);
  showLit({});
}

function lampTitle(amp, t) {
  return `${amp}: overloaded at t = ${t.toFixed(4)} s (${whenInWords(t)}); it passed 50 V and stays lit until RESET`;
}

function light(amp, t) {
  const lamp = ui.overloads.querySelector(`[data-amp="${amp}"]`);
  if (!lamp) return;
  lamp.classList.add("on");
  lamp.title = lampTitle(amp, t);
}

function showLit(lamps) {
  const lit = Object.entries(lamps).filter(([, t]) => t !== null && t !== undefined)
    .sort((a, b) => a[1] - b[1]);
  for (const lamp of ui.overloads.children) {
    const t = lamps[lamp.dataset.amp];
    if (t === undefined || t === null) {
      lamp.classList.remove("on");
      lamp.title = `${lamp.dataset.amp}: in range (within ±50 V)`;
    } else light(lamp.dataset.amp, t);
  }
  const key = lit.map(([a]) => a).join(",");
  if (ui.lit.dataset.key === key) return;
  ui.lit.dataset.key = key;
  ui.lit.replaceChildren(...(lit.length ? lit.map(([a, t]) => el("span", {
    className: "chip latched", dataset: { lit: a }, title: lampTitle(a, t) }, `${a} at ${t.toFixed(2)} s`))
    : [el("span", { className: "muted" }, "none lit")]));
  const first = lit[0];
  if (first) {
    const why = note(first[0]);
    const more = lit.length > 1 ? ` (and ${lit.length - 1} more)` : "";
    ui.note.querySelector("summary").replaceChildren(
      `${first[0]} overloaded ${whenInWords(first[1])}${more}; its lamp stays lit until RESET. `,
      why ? el("span", { className: "why-link" }, `Why does ${first[0]} trip?`) : "");
    ui.note.querySelector("p").textContent = why ? `${first[0]}: ${why}` : "";
    ui.note.hidden = false;
  } else {
    ui.note.hidden = true;
    ui.note.open = false;
  }
}

function onState(s) {
  for (const [rid, on_] of Object.entries(s.relays)) setRelay(rid, on_);
  showLit(s.lamps);
  const v = s.volts?.[ui.meterAmp.value];
  ui.meter.textContent = v === undefined ? "—" : v.toFixed(3);
}

function onEvents(events) {
  const lamps = { ...st.lamps };
  let changed = false;
  for (const e of events) {
    if (e.kind === "relay") setRelay(e.element, e.value === 1);
    else if (e.kind === "overload" && lamps[e.element] === undefined) {
      lamps[e.element] = e.t;
      changed = true;
    }
  }
  if (changed) { st.lamps = lamps; showLit(lamps); }
}

function setRelay(id, on_) {
  const e = document.getElementById(`relay-${id}`);
  if (!e) return;
  e.classList.toggle("on", !!on_);
  e.setAttribute("aria-label", `relay ${id} ${on_ ? "energized" : "released"}`);
}
