// The machine's switches: the mode, the speed, the time readouts, and who is in control.

import { $, on, st } from "./state.js";
import { send } from "./connection.js";
import { secondsInWords } from "./units.js";

const ui = {};
const DIAL_STEPS = 1000;
const cycle = { channel: null, lo: Infinity, hi: -Infinity, up: [], armed: false };
st.cycle = cycle;

export function initControls() {
  Object.assign(ui, { speed: $("#speed"), dial: $("#speed-dial"), words: $("#speed-words"),
                      tComputer: $("#t-computer"), tReal: $("#t-real"), lag: $("#lag"),
                      halted: $("#halted"), role: $("#role") });
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.addEventListener("click", () => send({ type: "mode", mode: b.dataset.mode }));
  }
  ui.speed.addEventListener("change", () => {
    if (ui.speed.value === "custom") return;
    send({ type: "speed", speed: ui.speed.value });
  });
  let last = 0;
  let timer = 0;
  const push = () => { last = performance.now(); send({ type: "speed", speed: dialSpeed() }); };
  ui.dial.addEventListener("input", () => {
    showSpeed(dialSpeed());
    clearTimeout(timer);
    // a few speeds a second while the dial moves; the last one always
    if (performance.now() - last > 250) push(); else timer = setTimeout(push, 260);
  });
  on("hello", onHello);
  on("state", onState);
  on("samples", measureCycle);
  on("fresh-paper", () => { cycle.up = []; cycle.lo = Infinity; cycle.hi = -Infinity; });
}

function alphaT() { return st.hello?.time_bases?.alpha_t ?? 1; }
function range() { return [0.05, Math.max(10, alphaT())]; }

function dialSpeed() {
  const [lo, hi] = range();
  let s = 10 ** (Math.log10(lo) + (Number(ui.dial.value) / DIAL_STEPS) * Math.log10(hi / lo));
  for (const snap of [1, alphaT()]) if (Math.abs(s / snap - 1) < 0.03) s = snap;
  return +s.toPrecision(3);
}

function dialPosition(speed) {
  const [lo, hi] = range();
  return Math.round(DIAL_STEPS * Math.log10(speed / lo) / Math.log10(hi / lo));
}

function onHello(h) {
  document.body.classList.toggle("viewer", !st.controller);
  ui.role.textContent = st.controller ? "you control this machine" : "viewer: watching only";
  ui.role.className = `badge ${st.controller ? "ok" : ""}`;
  ui.speed.querySelector('[value="real"]').textContent =
    `real machine (×${+alphaT().toPrecision(3)})`;
  cycle.channel = h.plot?.xy?.[0] ?? h.channels[0]?.name;
  cycle.up = [];
  showSpeed(h.speed);
}

/** The speed in words, and the dial and the preset list set to it. */
function showSpeed(sp) {
  const at = alphaT();
  if (sp === "max") {
    ui.speed.value = "max";
    ui.words.textContent = "max: as fast as the computer can, not paced";
    return;
  }
  ui.speed.value = sp === 1 ? "beac" : (Math.abs(sp - at) < 1e-9 ? "real" : "custom");
  if (document.activeElement !== ui.dial) ui.dial.value = String(dialPosition(sp));
  const parts = [];
  if (sp === 1) parts.push("the BEAC's own pace: 1 s of computer time takes 1 s");
  else if (sp < 1) parts.push(`slow motion: 1 s of computer time takes ${secondsInWords(1 / sp)}`);
  else parts.push(`${+sp.toPrecision(3)}× the BEAC's pace`);
  if (at !== 1) {
    parts.push(Math.abs(sp - at) < 1e-9 ? "the real machine's own pace"
      : `1 s of the real machine takes ${secondsInWords(at / sp)}`);
  }
  const period = cyclePeriod();
  if (period) parts.push(`one cycle takes ${secondsInWords(period / sp)} on the screen`);
  ui.words.textContent = parts.join("; ");
}

// One cycle of the plotter's X channel, measured from its upward crossings of mid-range
function measureCycle({ t0, dt, n, c, vals }) {
  const ch = st.hello.channels.find((x) => x.name === cycle.channel);
  if (!ch) return;
  for (let i = 0; i < n; i++) {
    const v = vals[i * c + ch.index];
    cycle.lo = Math.min(cycle.lo, v);
    cycle.hi = Math.max(cycle.hi, v);
    const mid = 0.5 * (cycle.lo + cycle.hi);
    const band = 0.1 * (cycle.hi - cycle.lo);
    if (v < mid - band) cycle.armed = true;
    else if (cycle.armed && v > mid) {
      cycle.armed = false;
      cycle.up.push(t0 + i * dt);
      if (cycle.up.length > 6) cycle.up.shift();
    }
  }
}

function cyclePeriod() {
  const u = cycle.up;
  if (u.length < 3) return null;
  return (u[u.length - 1] - u[1]) / (u.length - 2);
}

function onState(s) {
  ui.tComputer.textContent = s.t_computer.toFixed(3);
  ui.tReal.textContent = s.t_real.toFixed(4);
  ui.lag.textContent = s.lag_s.toFixed(3);
  ui.lag.parentElement.classList.toggle("warn", s.lag_s > 0.5);
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.classList.toggle("active", b.dataset.mode === s.mode);
    b.setAttribute("aria-pressed", String(b.dataset.mode === s.mode));
  }
  if (document.activeElement !== ui.dial || !st.controller) showSpeed(s.speed);
  ui.halted.hidden = !s.halted;
  ui.halted.textContent = s.halted ? `halted: ${s.halted}` : "";
  document.body.dataset.mode = s.mode;
}
