// Pots, physical parameters and hardware errors: the settings of the running patch.
//
// Every control shows what the server last said (the hello, then each "settings"
// broadcast), so a viewer's page follows the controller's knobs without a reload.  A typed
// value the machine cannot take is refused here with the reason, never clamped silently.

import { $, el, emit, on, st } from "./state.js";
import { send } from "./connection.js";

const ui = {};
const rows = new Map();      // pot name -> {dial, num, status, why}

export function initPots() {
  Object.assign(ui, { pots: $("#pots"), params: $("#params"), errors: $("#errors"),
                      knob: $("#knob"), knobName: $("#knob-name"), knobDial: $("#knob-dial"),
                      knobNum: $("#knob-num"), knobMeaning: $("#knob-meaning"),
                      knobStatus: $("#knob-status"), knobWhy: $("#knob-why") });
  ui.knobName.addEventListener("change", () => select(ui.knobName.value));
  wireDial(() => st.selectedPot, ui.knobDial, ui.knobNum, ui.knobStatus, ui.knobWhy);
  on("hello", onHello);
  on("settings", showSettings);
  on("ack", onAck);
  on("error", onError);
}

function onHello(h) {
  rows.clear();
  ui.pots.replaceChildren(...h.pots.map(potRow));
  ui.params.replaceChildren(...h.parameters.map(paramRow));
  buildErrors(h.hardware_errors);
  ui.knobName.replaceChildren(...h.pots.map((p) => new Option(p.name, p.name)));
  ui.knob.hidden = h.pots.length === 0;
  const preferred = h.plot?.knob;
  select(h.pots.some((p) => p.name === preferred) ? preferred : h.pots[0]?.name);
  showSettings();
}

/** Make a pot the one in the control bar. */
export function select(name) {
  if (!name) return;
  st.selectedPot = name;
  ui.knobName.value = name;
  const p = st.hello.pots.find((q) => q.name === name);
  ui.knobMeaning.textContent = p?.meaning ?? "";
  ui.knobDial.setAttribute("aria-label", `selected pot ${name}`);
  for (const [n, r] of rows) r.row.classList.toggle("selected", n === name);
  showPot(name);
  emit("pot-selected", name);
}

function showPot(name) {
  const v = st.pots[name];
  if (v === undefined) return;
  const r = rows.get(name);
  if (r && document.activeElement !== r.num) {
    if (document.activeElement !== r.dial) r.dial.value = String(v);
    r.num.value = v.toFixed(3);
  }
  if (name === st.selectedPot && document.activeElement !== ui.knobNum) {
    if (document.activeElement !== ui.knobDial) ui.knobDial.value = String(v);
    ui.knobNum.value = v.toFixed(3);
  }
}

function showSettings() {
  for (const name of Object.keys(st.pots)) showPot(name);
  for (const input of ui.params.querySelectorAll("input")) {
    const v = st.parameters[input.dataset.name];
    if (v !== undefined && document.activeElement !== input) input.value = v;
  }
  for (const box of ui.errors.querySelectorAll("input")) {
    const f = st.hardwareErrors[box.dataset.element] ?? {};
    box.checked = Object.values(f).some((v) => v !== 0);
    box.parentElement.querySelector(".fields").textContent = fieldsText(f);
  }
}

function setValues(values, status) {
  const id = send({ type: "set", values });
  if (id !== null && status) {
    status.classList.remove("acked", "refused");
    status.classList.add("pending");
    status.title = "sent; waiting for the machine";
    st.pending.set(id, status);
  }
}

function onAck(m) {
  const s = st.pending.get(m.id);
  if (!s) return;
  st.pending.delete(m.id);
  s.classList.remove("pending");
  s.classList.add("acked");
  s.title = `in force from t = ${m.applies_from.toFixed(4)} s of computer time`;
  const why = s.parentElement?.querySelector(".why");
  if (why) why.textContent = "";
}

function onError(m) {
  const s = st.pending.get(m.id);
  if (!s) return;
  st.pending.delete(m.id);
  s.classList.remove("pending");
  s.classList.add("refused");
  const why = s.parentElement?.querySelector(".why");
  if (why) why.textContent = `refused: ${m.message}`;
}

/** Why a typed pot setting cannot be taken, or null when it can. */
export function potRefusal(text) {
  const t = String(text).trim();
  if (t === "") return "type a setting from 0.000 to 1.000";
  const x = Number(t);
  if (!Number.isFinite(x)) return `“${t}” is not a number: a pot is set from 0.000 to 1.000`;
  if (x < 0 || x > 1) return `${x} is beyond the pot's end stop: a pot reads 0.000 (off) to 1.000 (all of its input)`;
  return null;
}

function wireDial(nameOf, dial, num, status, why) {
  const commit = (x) => {
    const name = nameOf();
    x = Math.round(Math.min(1, Math.max(0, x)) * 1e6) / 1e6;   // the dial's own end stops
    dial.value = String(x);
    num.value = x.toFixed(3);
    st.pots[name] = x;
    why.textContent = "";
    setValues({ [name]: x }, status);
    showPot(name);
  };
  dial.addEventListener("change", () => commit(Number(dial.value)));
  dial.addEventListener("input", () => { num.value = Number(dial.value).toFixed(3); });
  dial.addEventListener("keydown", (ev) => {
    if (!ev.shiftKey || !["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight"].includes(ev.key)) return;
    ev.preventDefault();       // shift + arrow: coarse steps of 0.01
    const up = ev.key === "ArrowUp" || ev.key === "ArrowRight";
    commit(Number(dial.value) + (up ? 0.01 : -0.01));
  });
  dial.addEventListener("wheel", (ev) => {
    if (dial.disabled) return;
    ev.preventDefault();
    commit(Number(dial.value) + (ev.deltaY < 0 ? 0.001 : -0.001) * (ev.shiftKey ? 10 : 1));
  }, { passive: false });
  num.addEventListener("change", () => {
    const no = potRefusal(num.value);
    if (no) {
      why.textContent = no;
      num.setAttribute("aria-invalid", "true");
      status.classList.remove("pending", "acked");
      status.classList.add("refused");
      return;
    }
    num.removeAttribute("aria-invalid");
    commit(Number(num.value));
  });
  // leaving a refused box puts back the setting in force and takes the refusal away
  num.addEventListener("blur", () => {
    if (num.getAttribute("aria-invalid") !== "true") return;
    num.removeAttribute("aria-invalid");
    why.textContent = "";
    status.classList.remove("refused");
    const v = st.pots[nameOf()];
    if (v !== undefined) num.value = v.toFixed(3);
  });
}

function potRow(p) {
  const id = `pot-${p.name.replace(".", "_")}`;
  const dial = el("input", { type: "range", min: "0", max: "1", step: "0.001", value: String(p.setting),
                             id, className: "control", title: `${p.name}: drag, or use the arrow keys (Shift: ×10)` });
  dial.setAttribute("aria-label", `pot ${p.name}`);
  const num = el("input", { type: "number", min: "0", max: "1", step: "0.001", value: p.setting.toFixed(3),
                            className: "control", title: "type a setting from 0.000 to 1.000 and press Enter" });
  num.setAttribute("aria-label", `pot ${p.name} setting`);
  const status = el("span", { className: "status" });
  const why = el("span", { className: "why", role: "status" });
  const name = el("label", { className: "name", htmlFor: id }, p.name);
  const row = el("div", { className: "knob", dataset: { pot: p.name } }, name, dial, num, status,
                 el("span", { className: "meaning" }, p.meaning), why);
  row.addEventListener("focusin", () => select(p.name));
  row.addEventListener("pointerdown", () => select(p.name));
  wireDial(() => p.name, dial, num, status, why);
  rows.set(p.name, { row, dial, num, status, why });
  return row;
}

function paramRow(p) {
  const input = el("input", { value: p.value, className: "control", dataset: { name: p.name },
                              title: "a value with its unit, e.g. 40000 ft*lbf; press Enter" });
  input.setAttribute("aria-label", `parameter ${p.name} with units`);
  const status = el("span", { className: "status" });
  const why = el("span", { className: "why", role: "status" });
  input.addEventListener("change", () => {
    if (input.value.trim() === "") { why.textContent = "type a value with its unit"; return; }
    setValues({ [p.name]: input.value }, status);
  });
  return el("label", { className: "param" }, el("span", { className: "name" }, p.name), input, status,
            el("span", { className: "meaning" }, p.meaning), why);
}

function fieldsText(f) {
  const shown = Object.entries(f).filter(([, v]) => v !== 0).map(([k, v]) => `${k} = ${v}`);
  return shown.length ? shown.join(", ") : "ideal";
}

function buildErrors(errors) {
  const entries = Object.entries(errors);
  ui.errors.replaceChildren(...(entries.length ? entries.map(([eid, fields]) => {
    const box = el("input", { type: "checkbox", className: "control", dataset: { element: eid },
                              checked: Object.values(fields).some((v) => v !== 0) });
    box.setAttribute("aria-label", `hardware errors of ${eid}`);
    box.addEventListener("change", () => setValues({ [`${eid}.errors`]: box.checked ? "on" : "off" }));
    return el("label", { className: "errbox", title: `on: ${eid} behaves like the 1959 hardware (its gain and offset errors, a multiplier's quadrant mismatch); off: an ideal element` },
              box, el("span", { className: "name" }, ` ${eid} `), el("span", { className: "fields muted" }, fieldsText(fields)));
  }) : [el("p", { className: "muted" }, "This patch declares no hardware errors.")]));
}
