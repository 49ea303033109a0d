// The console's one shared session state, and the bus its modules talk over.
//
// Every panel (plotter, recorder, controls, and later the patch board and the machine)
// is an ES module that reads `st` and listens on the bus; only connection.js writes the
// session's own fields.  Messages from the server are re-emitted as bus events of the same
// name ("hello", "state", "settings", "events", "samples", "ack", "error"), plus
// "fresh-paper" when the machine starts again from its initial conditions and "layout"
// when the screen's arrangement changes (presentation mode, a drawer opened).

export const st = {
  // the session
  session: null, token: null, viewer: null, ws: null, hello: null, controller: false,
  nextId: 1, pending: new Map(), retry: 0, closedByUs: false, seq: 0,
  // what the machine is doing, as last heard
  mode: "RESET", speed: 1, lastT: 0, frames: 0, gaps: 0, relayTimes: [], lamps: {},
  pots: {}, parameters: {}, hardwareErrors: {},
  // what the page shows
  selectedPot: null, present: false, runs: 0,
  acks: [], errors: [], exports: 0,
};
window.beacConsole = st;   // for tests and the curious: the console's live state

const bus = new EventTarget();

export function on(type, fn) {
  bus.addEventListener(type, (ev) => fn(ev.detail));
}

export function emit(type, detail) {
  bus.dispatchEvent(new CustomEvent(type, { detail }));
}

export const $ = (sel) => document.querySelector(sel);

export function el(tag, props = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k === "dataset") Object.assign(e.dataset, v);
    else if (k in e && k !== "list") e[k] = v;
    else e.setAttribute(k, v);
  }
  e.append(...children.filter((c) => c !== null && c !== undefined));
  return e;
}

/** Append src onto dst in place.  `dst.push(...src)` passes every element as an argument
 *  and overflows the call stack once a long run at full speed has buffered ~100,000
 *  samples between two drawn frames. */
export function append(dst, src) {
  for (let i = 0; i < src.length; i++) dst.push(src[i]);
  return dst;
}

export function toast(text, ms = 5000) {
  const t = $("#toast");
  t.textContent = text;
  t.hidden = false;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => { t.hidden = true; }, ms);
}

export function channel(name) {
  return st.hello?.channels.find((c) => c.name === name);
}

export function channelIndex(name) {
  return st.hello ? st.hello.channels.findIndex((c) => c.name === name) : -1;
}
