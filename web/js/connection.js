// The session and its websocket (docs/protocol.md): make or join a session, keep the
// socket open, decode sample frames, and put every message on the bus.

import { emit, st } from "./state.js";

const FRAME_HEADER = 36;

export function readHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  return { session: h.get("session"), token: h.get("token"), viewer: h.get("viewer") };
}

export async function newSession(patch) {
  const r = await fetch("/api/sessions", {
    method: "POST", headers: { "content-type": "application/json" },
    body: JSON.stringify({ patch }),
  });
  if (!r.ok) throw new Error(await errorText(r));
  const s = await r.json();
  location.hash = `session=${s.id}&token=${s.token}&viewer=${s.viewer}`;
  st.session = s.id;
  st.token = s.token;
  st.viewer = s.viewer;
  return s;
}

export async function errorText(r) {
  try {
    const j = await r.json();
    if (typeof j.detail === "string") return j.detail;
    return j.detail.map((d) => d.msg).join("; ");
  } catch { return `HTTP ${r.status}`; }
}

/** The link that shows the same machine read-only: the viewer id, and no ?patch=. */
export function viewerLink() {
  const url = new URL(location.origin + location.pathname);
  url.hash = `session=${st.viewer ?? st.session}`;
  return url.toString();
}

export function connect(onGone) {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const q = st.token ? `?token=${encodeURIComponent(st.token)}` : "";
  const ws = new WebSocket(`${proto}://${location.host}/ws/sessions/${st.session}${q}`);
  ws.binaryType = "arraybuffer";
  st.ws = ws;
  emit("connection", { text: "connecting…", cls: "" });
  ws.onopen = () => { st.retry = 0; emit("connection", { text: "connected", cls: "ok" }); };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") onMessage(JSON.parse(ev.data));
    else onFrame(ev.data);
  };
  ws.onclose = (ev) => {
    if (st.closedByUs) return;
    if (ev.code === 4404 || ev.code === 4410) {
      emit("connection", { text: ev.code === 4410 ? "session expired" : "session gone",
                           cls: "bad" });
      onGone();
      return;
    }
    if (ev.code === 4403) {
      emit("connection", { text: "refused: wrong link", cls: "bad" });
      return;
    }
    const wait = Math.min(5000, 300 * 2 ** st.retry++);
    emit("connection", { text: `reconnecting in ${(wait / 1000).toFixed(1)} s`, cls: "bad" });
    setTimeout(() => connect(onGone), wait);
  };
}

/** Send a control; its id, or null (and a word to the user) when not connected. */
export function send(msg) {
  if (!st.ws || st.ws.readyState !== WebSocket.OPEN) {
    emit("notice", "not connected: wait for the badge to say “connected”");
    return null;
  }
  const id = st.nextId++;
  st.ws.send(JSON.stringify({ ...msg, id }));
  return id;
}

export function sendSeen() {
  if (st.ws && st.ws.readyState === WebSocket.OPEN) {
    st.ws.send(JSON.stringify({ type: "seen", seq: st.seq }));
  }
}

function freshPaper(why) {
  st.lastT = 0;
  emit("fresh-paper", why);
}

function onMessage(m) {
  switch (m.type) {
    case "hello": {
      st.hello = m;
      st.controller = m.role === "controller";
      if (m.viewer) st.viewer = m.viewer;
      st.mode = m.mode;
      st.speed = m.speed;
      st.relayTimes = [];
      st.lastT = 0;
      applySettings(m.settings ?? {
        pots: m.pots, parameters: m.parameters, hardware_errors: m.hardware_errors });
      emit("hello", m);
      break;
    }
    case "state": {
      const was = st.mode;
      st.mode = m.mode;
      st.speed = m.speed;
      st.lamps = m.lamps;
      if (m.mode === "RESET" && was !== "RESET") freshPaper("reset");
      emit("state", m);
      break;
    }
    case "settings": applySettings(m); emit("settings", m); break;
    case "events": onEvents(m.events); break;
    case "ack": st.acks.push(m); emit("ack", m); break;
    case "error": st.errors.push(m); emit("error", m); break;
    case "gap": st.gaps += 1; break;
    default: break;
  }
}

function applySettings(s) {
  if (s.pots) st.pots = Object.fromEntries(s.pots.map((p) => [p.name, p.setting]));
  if (s.parameters) st.parameters = Object.fromEntries(s.parameters.map((p) => [p.name, p.value]));
  if (s.hardware_errors) st.hardwareErrors = s.hardware_errors;
}

function onEvents(events) {
  for (const e of events) if (e.kind === "relay") st.relayTimes.push(e.t);
  if (st.relayTimes.length > 5000) st.relayTimes.splice(0, st.relayTimes.length - 5000);
  emit("events", events);
}

function onFrame(buf) {
  if (!st.hello) return;
  const dv = new DataView(buf);
  const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
  if (magic !== "BEAC" || dv.getUint8(5) !== 1) return;
  const flags = dv.getUint16(6, true);
  st.seq = dv.getUint32(8, true);
  const n = dv.getUint32(12, true);
  const c = dv.getUint32(16, true);
  const t0 = dv.getFloat64(20, true);
  const dt = dv.getFloat64(28, true);
  const vals = new Float32Array(buf, FRAME_HEADER, n * c);
  // time never runs backwards on one machine except from its initial conditions
  if (t0 < st.lastT - 0.5 * dt) freshPaper("restart");
  if (flags & 2) {
    const at = FRAME_HEADER + 4 * n * c;
    const len = dv.getUint32(at, true);
    onEvents(JSON.parse(new TextDecoder().decode(new Uint8Array(buf, at + 4, len))));
  }
  st.frames += 1;
  st.lastT = t0 + (n - 1) * dt;
  emit("samples", { t0, dt, n, c, vals });
}
