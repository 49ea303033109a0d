"""Live sessions over websockets: pacing, broadcast, backpressure, controls.

One runner task per session advances its machine in chunks paced against the
wall clock (``speed`` computer seconds per wall second: 1 is the BEAC's own
pace, alpha_t the real machine's, ``max`` as fast as the clients take it) and
broadcasts what each chunk produced.  The machine is computed once, whatever
the number of watchers.  Wall-clock pacing is a thin layer over a simulation
that knows nothing of wall clocks (SimPy's RealtimeEnvironment): when the
machine cannot keep up, the lag is reported, and the clock is never slowed
silently.

Per client, a bounded queue: when a client reads too slowly, its oldest
sample frames are dropped (for that client only) and a ``gap`` message tells
its plot what is missing; events and acks are never dropped, states are
merged to the latest.  The runner stops when the last client leaves, so a
disconnect leaves no task running; the machine keeps its state for the next
connection.  The message formats are in ``docs/protocol.md``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import struct
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..engine.errors import BeacError
from ..engine.machine import MODES, Machine
from ..engine.units import parse_unit
from ..jobs.points import compiled
from .guards import Bucket, Buckets
from .settings import ServerSettings

log = logging.getLogger("beac.stream")

WS_UNKNOWN = 4404
WS_FORBIDDEN = 4403
WS_EXPIRED = 4410
WS_TOO_MANY = 4429
WS_TOO_LARGE = 1009
MAX_FAILURES = 3
"""Unexpected failures of one session's runner in a row before it stops for good."""

FRAME = struct.Struct("<4sBBHIIIdd")
"""magic b'BEAC', version, kind (1 = samples), flags (bit 0: a gap precedes; bit 1: events
follow the values), sequence, samples, channels, t0 (computer s of the first sample), dt
(computer s between samples).  With bit 1 the values are followed by a uint32 length and
that many bytes of UTF-8 JSON: the chunk's events, as in an ``events`` message."""
FLAG_GAP = 1
FLAG_EVENTS = 2
FRAME_VERSION = 1
KIND_SAMPLES = 1
EVENT_BYTES = 96
"""What one queued event is counted as against a client's cap (its JSON size)."""
MESSAGE_BYTES = 512
"""What one queued control message (hello, ack, error, state) is counted as."""
SMALL_QUEUED = 256
"""Acks, errors and pongs a client's queue holds at most: past it, the oldest of them go
(a client that reads none of them has no use for them, and they must not pile up)."""
SMALL_KINDS = ("ack", "error", "pong")
SUPERSEDED = ("state", "settings")
"""Messages a newer one of the same kind replaces in a client's queue, where it stands."""
MIN_SPEED = 1e-6
"""Slowest speed a client may ask for (computer seconds per wall second): a microsecond
of the BEAC's time a second (below it, a run would not visibly move in a lesson)."""
MAX_SPEED = 1e6
"""Fastest numeric speed (``max`` runs as fast as the server can)."""
MAX_IN_FLIGHT = 8
"""At max speed, frames a reporting client may have been sent but not yet drawn."""
EVENT_KINDS = ("relay", "overload", "limit_hi", "limit_lo", "limit_release", "divisor")


def encode_samples(seq: int, t0: float, dt: float, values: np.ndarray, gap: bool,
                   events: list[dict[str, Any]] | None = None) -> bytes:
    """Header + float32 array (samples x channels, row-major), little-endian,
    then the chunk's events as length-prefixed JSON when there are any."""
    n, c = values.shape
    flags = (FLAG_GAP if gap else 0) | (FLAG_EVENTS if events else 0)
    head = FRAME.pack(b"BEAC", FRAME_VERSION, KIND_SAMPLES, flags, seq, n, c, t0, dt)
    body = np.ascontiguousarray(values, dtype="<f4").tobytes()
    if not events:
        return head + body
    js = json.dumps(events).encode()
    return head + body + struct.pack("<I", len(js)) + js


def decode_samples(buf: bytes) -> tuple[dict[str, Any], np.ndarray]:
    """(header fields with ``events``, values) of a samples frame."""
    magic, ver, kind, flags, seq, n, c, t0, dt = FRAME.unpack_from(buf)
    if magic != b"BEAC" or kind != KIND_SAMPLES:
        raise ValueError("not a BEAC samples frame")
    data = np.frombuffer(buf, dtype="<f4", count=n * c, offset=FRAME.size).reshape(n, c)
    events: list[dict[str, Any]] = []
    if flags & FLAG_EVENTS:
        at = FRAME.size + 4 * n * c
        (length,) = struct.unpack_from("<I", buf, at)
        events = json.loads(bytes(buf[at + 4:at + 4 + length]))
    return {"version": ver, "seq": seq, "gap": bool(flags & FLAG_GAP), "t0": t0, "dt": dt,
            "events": events}, data


@dataclass(frozen=True)
class Encoded:
    """A message already encoded as JSON text (shared by every client)."""

    text: str
    count: int = 0          # events it carries


@dataclass(frozen=True)
class Framed:
    """A samples frame and the events it carries (kept if the frame is dropped)."""

    data: bytes
    events: list[dict[str, Any]]


def _queued_bytes(kind: str, payload: Any) -> int:
    """What a queued message counts against its client's cap."""
    if kind == "samples":
        return len(payload[0].data)
    return EVENT_BYTES * payload.count if kind == "events" else MESSAGE_BYTES


@dataclass(eq=False)
class Client:
    ws: WebSocket
    controller: bool
    cap_bytes: int
    queue: deque[tuple[str, Any]] = field(default_factory=deque)
    queued_bytes: int = 0
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    gap_from: float | None = None
    gap_to: float | None = None
    dropped: int = 0
    events_dropped: int = 0
    controls: deque[float] = field(default_factory=deque)
    closed: bool = False
    last_seen: int | None = None      # last frame the client reported drawn ("seen")

    def push(self, kind: str, payload: Any, t_range: tuple[float, float] | None = None) -> None:
        """Queue a message within the byte cap.

        A state or a settings message replaces the queued one; a hello (a patch
        change) replaces everything queued of the session before it (its hello,
        settings, state, frames and events), keeping acks, errors and pongs, of which
        at most :data:`SMALL_QUEUED` wait.  When the cap is reached the oldest sample
        frames give way, then the oldest events messages, and the gap message counts
        what was lost.  State and events are encoded once for every client.  So what a
        client that reads nothing holds stays bounded, whatever its controller does.
        """
        if self.closed:
            return
        if kind in SUPERSEDED:
            for i, (k, _) in enumerate(self.queue):
                if k == kind:
                    self.queue[i] = (kind, payload)
                    self.wake.set()
                    return
        if kind == "hello" and self.queue:
            self.queue = deque(m for m in self.queue if m[0] in SMALL_KINDS)
            self.queued_bytes = sum(_queued_bytes(*m) for m in self.queue)
            # the frames and events lost were the old patch's: no gap to report in the new
            self.gap_from = self.gap_to = None
            self.events_dropped = 0
        if kind in SMALL_KINDS:
            small = [i for i, (k, _) in enumerate(self.queue) if k in SMALL_KINDS]
            if len(small) >= SMALL_QUEUED:
                del self.queue[small[0]]
                self.queued_bytes -= MESSAGE_BYTES
        if kind == "events":
            size = EVENT_BYTES * payload.count
        elif kind == "samples":
            if isinstance(payload, Framed):
                size = len(payload.data)
            else:
                payload = Framed(payload, [])
                size = len(payload.data)
            payload = (payload, t_range)
        else:
            size = MESSAGE_BYTES
        self.queue.append((kind, payload))
        self.queued_bytes += size
        self._shed(keep_last_samples=kind == "samples")
        self.wake.set()

    def _shed(self, keep_last_samples: bool = False) -> None:
        while self.queued_bytes > self.cap_bytes:
            frames = [i for i, (k, _) in enumerate(self.queue) if k == "samples"]
            if keep_last_samples and frames:
                frames = frames[:-1] if len(frames) > 1 else []
            if frames:
                _, (old, rng) = self.queue[frames[0]]
                del self.queue[frames[0]]
                self.queued_bytes -= len(old.data)
                if old.events:
                    # the events must still arrive: as a message in the frame's place
                    msg = Encoded(json.dumps({"type": "events", "events": old.events}),
                                  len(old.events))
                    self.queue.insert(frames[0], ("events", msg))
                    self.queued_bytes += EVENT_BYTES * msg.count
                self.dropped += 1
                self.gap_from = rng[0] if self.gap_from is None else min(self.gap_from, rng[0])
                self.gap_to = rng[1] if self.gap_to is None else max(self.gap_to, rng[1])
                continue
            idx = next((i for i, (k, _) in enumerate(self.queue) if k == "events"), None)
            if idx is None:
                break
            _, evs = self.queue[idx]
            del self.queue[idx]
            self.queued_bytes -= EVENT_BYTES * evs.count
            self.events_dropped += evs.count

    def allow_control(self, per_second: float) -> bool:
        now = time.monotonic()
        while self.controls and now - self.controls[0] > 1.0:
            self.controls.popleft()
        if len(self.controls) >= per_second:
            return False
        self.controls.append(now)
        return True


async def sender(client: Client) -> None:
    """Drain one client's queue; only this task waits on a slow socket."""
    try:
        while not client.closed:
            await client.wake.wait()
            client.wake.clear()
            while client.queue:
                if client.gap_from is not None or client.events_dropped:
                    gap = {"type": "gap", "t_from": client.gap_from, "t_to": client.gap_to,
                           "frames_dropped": client.dropped,
                           "events_dropped": client.events_dropped}
                    client.gap_from = client.gap_to = None
                    client.events_dropped = 0
                    await client.ws.send_text(json.dumps(gap))
                kind, payload = client.queue.popleft()
                if kind == "samples":
                    framed, _ = payload
                    client.queued_bytes -= len(framed.data)
                    await client.ws.send_bytes(framed.data)
                else:
                    client.queued_bytes -= _queued_bytes(kind, payload)
                    text = payload.text if isinstance(payload, Encoded) else json.dumps(payload)
                    await client.ws.send_text(text)
    except (WebSocketDisconnect, RuntimeError, ConnectionError):
        client.closed = True


def _speed_value(speed: Any, machine: Machine) -> float:
    """'beac'/1, 'real'/alpha_t, 'max' (inf), or a positive number."""
    if isinstance(speed, str):
        key = speed.strip().lower()
        if key in ("max", "inf"):
            return math.inf
        if key == "beac":
            return 1.0
        if key == "real":
            return machine.alpha_t
        try:
            speed = float(key)
        except ValueError:
            raise BeacError(f"speed must be 'beac', 'real', 'max' or a number, got {speed!r}",
                            field="speed") from None
    if isinstance(speed, bool) or not isinstance(speed, int | float) or not math.isfinite(speed) \
            or not MIN_SPEED <= speed <= MAX_SPEED:
        raise BeacError(f"speed must be a number of computer seconds per wall second from "
                        f"{MIN_SPEED:g} to {MAX_SPEED:g}, or 'beac', 'real', 'max'",
                        field="speed")
    return float(speed)


def quantity_text(q: Any) -> str:
    """A parameter as a person writes it and pint reads it back: ``0.979 ft²``,
    ``0.1 lbf·s/ft`` (pint's compact pretty format), a plain number as ``4.85``."""
    if not hasattr(q, "units"):
        return f"{q:g}"
    if q.dimensionless and str(q.units) == "dimensionless":
        return f"{q.magnitude:g}"
    return f"{q:~gP}"


def parameter_texts(m: Machine) -> dict[str, str]:
    """Each of the machine's parameters as :func:`quantity_text` writes it, kept with the
    namespace of its settings (pint's formatting took a sixth of a server's time while
    sessions changed patch as fast as they may, each change telling every client)."""
    ns = m.net.namespace(m.settings)
    texts = ns.memo.get("parameter_texts")
    if texts is None:
        texts = ns.memo["parameter_texts"] = {k: quantity_text(ns[k])
                                              for k in m.patch.parameters}
    return texts


def check_curve(m: Machine) -> dict[str, Any] | None:
    """The curve a patch declares under ``[plot] check``, in volts of the plotted sign.

    ``kind = "polytropic"``: ``y = y0 (x0/x)^exponent`` (P x^k = const, Fig. 10), over
    x from a tenth of x0 to 1.3 x0.
    """
    spec = m.patch.plot.get("check")
    if not isinstance(spec, dict) or spec.get("kind") != "polytropic":
        return None
    chans = m.channels
    cx, cy = chans.get(str(spec.get("x"))), chans.get(str(spec.get("y")))
    if cx is None or cy is None:
        return None
    ns = m.net.namespace(m.settings)
    try:
        n = float(ns[spec["exponent"]].to("").magnitude)
        x0 = float(ns[spec["x0"]].to(parse_unit(cx.unit)).magnitude)
        y0 = float(ns[spec["y0"]].to(parse_unit(cy.unit)).magnitude)
    except Exception:     # a malformed declaration draws nothing rather than failing
        return None
    xs = np.linspace(0.1 * x0, 1.3 * x0, 60)
    ys = y0 * (x0 / xs) ** n
    keep = ys / abs(cy.factor) <= 60.0
    return {"label": f"{spec['y']} {spec['x']}^{n:g} = const",
            "x": (xs[keep] / abs(cx.factor)).tolist(), "y": (ys[keep] / abs(cy.factor)).tolist()}


class Live:
    """The streaming side of one session."""

    def __init__(self, session: Any, cfg: ServerSettings) -> None:
        self.session = session
        self.cfg = cfg
        self.clients: set[Client] = set()
        self.controls: asyncio.Queue[tuple[Client, dict[str, Any]]] = asyncio.Queue()
        self.task: asyncio.Task[None] | None = None
        self.speed = session.machine.alpha_t
        self.seq = 0
        self.lag = 0.0
        self._ref: tuple[float, float] | None = None     # (wall, computer) pacing origin
        self._last_state = 0.0
        self.failures = 0

    @property
    def running(self) -> bool:
        return self.task is not None and not self.task.done()

    @property
    def machine(self) -> Machine:
        return self.session.machine

    # -- messages --------------------------------------------------------------
    def hello(self, client: Client, body: dict[str, Any] | None = None) -> dict[str, Any]:
        """The hello for ``client``: the session's description (``body``, from
        :meth:`hello_body`) with the client's role."""
        body = self.hello_body() if body is None else body
        return {**body, "role": "controller" if client.controller else "viewer",
                **({"viewer": self.session.viewer} if client.controller else {})}

    def hello_body(self) -> dict[str, Any]:
        """What every client's hello says of the session, built once for all the clients a
        patch change tells (a session may have dozens).  Its pot values and parameters' texts
        are kept with the settings' namespace (``Network.pot_values``, :func:`parameter_texts`):
        worked out with pint, pescara's took 3 ms of each hello."""
        m = self.machine
        p = m.patch
        chans = list(m.channels.values())
        pots = m.pot_values()
        texts = parameter_texts(m)
        return {
            "type": "hello", "protocol": 1, "session": self.session.viewer,
            "patch": {"id": p.id, "title": p.title, "figure": p.figure, "group": p.group,
                      "description": p.description},
            "channels": [{"index": i, "name": c.name, "element": c.element, "unit": c.unit,
                          "per_volt": c.factor, "label": c.label} for i, c in enumerate(chans)],
            "pots": [{"name": k, "setting": v, "meaning": p.pots[k].meaning}
                     for k, v in pots.items()],
            "parameters": [{"name": k, "value": texts[k], "meaning": s.meaning}
                           for k, s in p.parameters.items()],
            "relays": p.relays, "amplifiers": p.amplifiers,
            "hardware_errors": m.net.error_values(m.settings),
            "settings": self.settings_message(pots),
            "plot": p.plot,
            "check_curve": check_curve(m),
            "time_bases": {"computer": "s", "real": "computer time / alpha_t",
                           "alpha_t": m.alpha_t},
            "sample_dt": m.options.sample_dt, "mode": m.mode, "speed": self._speed_out(),
            "frame": {"header": "<4sBBHIIIdd", "header_bytes": FRAME.size,
                      "dtype": "<f4", "order": "samples x channels"},
        }

    def settings_message(self, pots: dict[str, float] | None = None) -> dict[str, Any]:
        """Every setting a viewer's controls show: sent to everyone after each change, so
        that a viewer's pots follow the controller's without a reload.  ``pots``: the
        machine's pot values, when the caller has them."""
        m = self.machine
        pots = m.pot_values() if pots is None else pots
        texts = parameter_texts(m)
        return {"type": "settings",
                "pots": [{"name": k, "setting": v} for k, v in pots.items()],
                "parameters": [{"name": k, "value": texts[k]} for k in m.patch.parameters],
                "hardware_errors": m.net.error_values(m.settings),
                "speed": self._speed_out(), "mode": m.mode}

    def _speed_out(self) -> float | str:
        return "max" if math.isinf(self.speed) else self.speed

    def state(self) -> dict[str, Any]:
        m = self.machine
        v = m.sim.signals()
        idx = m.net.signal_index
        return {"type": "state", "mode": m.mode, "t_computer": m.t, "t_real": m.t_real,
                "speed": self._speed_out(), "lag_s": self.lag,
                "lamps": {k: t for k, t in m.lamps.items() if t is not None},
                "relays": m.relays, "halted": m.sim.halted,
                "volts": {a: float(v[idx[a]]) for a in m.patch.amplifiers}}

    def broadcast(self, kind: str, payload: Any, rng: tuple[float, float] | None = None) -> None:
        if kind == "state":
            payload = Encoded(json.dumps(payload))       # encoded once for every client
        for c in list(self.clients):
            c.push(kind, payload, rng)

    # -- clients ---------------------------------------------------------------
    def attach(self, client: Client) -> None:
        self.clients.add(client)
        client.push("hello", self.hello(client))
        client.push("state", self.state())
        if self.task is None or self.task.done():
            self._ref = None
            self.task = asyncio.get_running_loop().create_task(self.run())

    async def detach(self, client: Client) -> None:
        self.clients.discard(client)
        client.closed = True
        client.wake.set()
        if not self.clients and self.task is not None:
            self.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self.task
            self.task = None

    async def stop(self, code: int = 1001, reason: str = "session deleted") -> None:
        for c in list(self.clients):
            with contextlib.suppress(Exception):
                await c.ws.close(code, reason)
            await self.detach(c)

    # -- controls --------------------------------------------------------------
    def _apply(self, client: Client, msg: dict[str, Any]) -> None:
        m = self.machine
        kind = msg.get("type")
        mid = msg.get("id")
        try:
            if kind == "set":
                values = msg.get("values")
                if not isinstance(values, dict) or not values or len(values) > 64:
                    raise BeacError("'values' must be an object of 1 to 64 NAME: VALUE pairs",
                                    field="values")
                m.assign(values)
            elif kind == "mode":
                mode = msg.get("mode")
                if mode not in MODES:
                    raise BeacError(f"mode must be one of {', '.join(MODES)}", field="mode")
                m.set_mode(str(mode))
                self._ref = None
            elif kind == "speed":
                self.speed = _speed_value(msg.get("speed"), m)
                self._ref = None
            elif kind == "patch":
                settings = msg.get("settings") or {}
                if not isinstance(settings, dict) or len(settings) > 64:
                    raise BeacError("'settings' must be an object of at most 64 NAME: VALUE "
                                    "pairs", field="settings")
                # the patch compiled once and kept, as for a new session: built from its
                # file at every change, pescara's cost the event loop 15 ms, and a flood of
                # changes from one address held /healthz back for seconds
                patch, net = compiled(msg.get("patch"), None)
                new = Machine(patch, network=net, assignments=settings, mode="RESET")
                self.session.machine = new
                self.speed = new.alpha_t
                self._ref = None
                body = self.hello_body()
                for c in self.clients:
                    c.push("hello", self.hello(c, body))
            client.push("ack", {"type": "ack", "id": mid, "of": kind, "applies_from": m.t
                                if kind != "patch" else 0.0})
            if kind in ("set", "speed"):
                self.broadcast("settings", self.settings_message())
            self.broadcast("state", self.state())
        except BeacError as exc:
            client.push("error", {"type": "error", "id": mid, "message": exc.message,
                                  "field": exc.field, "element": exc.element})
        except (ArithmeticError, ValueError, TypeError, RecursionError) as exc:
            # a value the checks above let through: refused, and the session goes on
            log.warning("control %r refused: %s: %s", kind, type(exc).__name__, exc)
            client.push("error", {"type": "error", "id": mid, "message": "could not apply "
                                  f"this {kind}: {type(exc).__name__}", "field": None,
                                  "element": None})

    # -- the runner --------------------------------------------------------------
    async def run(self) -> None:
        """Stream while anyone watches; an unexpected failure puts the machine in HOLD,
        tells every client, and the runner goes on (it stops after MAX_FAILURES in a row,
        closing every connection with 1011 so that nobody waits on a silent stream)."""
        while self.clients:
            try:
                await self._run()
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self.failures += 1
                log.exception("session %s: the runner failed", self.session.id)
                with contextlib.suppress(Exception):
                    self.machine.set_mode("HOLD")
                msg = (f"the machine stopped at t = {self.machine.t:.6g} s "
                       f"({type(exc).__name__}); it is in HOLD")
                self.broadcast("error", {"type": "error", "id": None, "message": msg,
                                         "field": None, "element": None})
                self.broadcast("state", self.state())
                if self.failures >= MAX_FAILURES:
                    for c in list(self.clients):
                        with contextlib.suppress(Exception):
                            await c.ws.close(1011, "the session's machine failed; reload")
                        c.closed = True
                    return
                await asyncio.sleep(0.1)

    async def _run(self) -> None:
        cfg = self.cfg
        tick = 1.0 / cfg.stream_fps
        loop = asyncio.get_running_loop()
        while self.clients:
            if not self.controls.empty():
                # under the session's lock, as every change of the machine: a runner
                # cancelled mid-chunk may still hold it (see below)
                async with self.session.lock:
                    while not self.controls.empty():
                        client, msg = self.controls.get_nowait()
                        self._apply(client, msg)
            m = self.machine
            now = loop.time()
            if m.mode == "OPERATE" and not m.sim.halted and m.t < cfg.max_session_computer_s:
                if self._ref is None:
                    self._ref = (now, m.t)
                if math.isinf(self.speed):
                    # as fast as the clients take it: only while someone has room and,
                    # if it reports what it has drawn, is not too far behind
                    if not any(c.queued_bytes < c.cap_bytes // 2 and
                               (c.last_seen is None or self.seq - c.last_seen < MAX_IN_FLIGHT)
                               for c in self.clients):
                        await asyncio.sleep(tick / 4)
                        continue
                    target = m.t + self._max_chunk()
                else:
                    target = self._ref[1] + self.speed * (now - self._ref[0])
                    target = min(target, m.t + cfg.max_chunk_computer_s)
                target = min(target, cfg.max_session_computer_s)
                if target > m.t:
                    async with self.session.lock:
                        # the chunk's thread cannot be stopped: when the runner is
                        # cancelled (its last client gone), the lock is kept until the
                        # thread returns, so that no reconnect or PUT .../settings changes
                        # the machine's arrays while the kernel computes on them
                        work = asyncio.ensure_future(asyncio.to_thread(m.run_until, target))
                        try:
                            chunk = await asyncio.shield(work)
                        except asyncio.CancelledError:
                            await asyncio.wait({work})
                            raise
                    self._publish(chunk)
                    self.failures = 0
                if not math.isinf(self.speed):
                    self.lag = max(0.0, self._ref[1] + self.speed * (loop.time() - self._ref[0])
                                   - m.t)
                else:
                    self.lag = 0.0
            else:
                self._ref = None
                self.lag = 0.0
            if loop.time() - self._last_state > 1.0 / cfg.state_hz:
                self._last_state = loop.time()
                self.broadcast("state", self.state())
            await asyncio.sleep(0 if math.isinf(self.speed) else
                                max(0.0, tick - (loop.time() - now)))

    def _max_chunk(self) -> float:
        """Computer time of one max-speed chunk: a frame fits a quarter of a client queue."""
        m = self.machine
        per_sample = 4 * max(len(m.channels), 1)
        n = max(16, self.cfg.client_queue_bytes // 4 // per_sample)
        return min(self.cfg.max_chunk_computer_s, n * m.options.sample_dt)

    def _stride(self) -> int:
        m = self.machine
        rate = self.cfg.display_rate
        if math.isinf(self.speed):
            return 1
        return max(1, math.ceil(self.speed / m.options.sample_dt / rate))

    def _publish(self, chunk: Any) -> None:
        m = self.machine
        evs = [e.to_dict() for e in chunk.events if e.kind in EVENT_KINDS]
        sent = False
        if chunk.times.size:
            dt = m.options.sample_dt
            stride = self._stride()
            k = np.rint(chunk.times / dt).astype(np.int64)
            keep = (k % stride) == 0
            if keep.any():
                idx = [c.signal for c in m.channels.values()]
                vals = chunk.values[keep][:, idx]
                t0 = float(chunk.times[keep][0])
                self.seq += 1
                # the events ride in the frame; a client that drops the frame gets them
                # in an events message (Client.push), so none is lost
                frame = encode_samples(self.seq, t0, dt * stride, vals, False, evs)
                self.broadcast("samples", Framed(frame, evs), (t0, float(chunk.times[keep][-1])))
                sent = True
        if evs and not sent:
            self.broadcast("events", Encoded(json.dumps({"type": "events", "events": evs}),
                                             len(evs)))
        if chunk.status != "ok":
            self.broadcast("state", self.state())


class Doorman:
    """Who may hold a websocket, and how fast anyone may talk on one.

    Every message a client sends, of whatever kind (pings, ``seen``, garbage,
    refused controls, binary), costs a token of its connection's bucket and of
    its address's; a client that runs either dry is closed with 4429, so a
    flood costs the event loop a bounded amount of work and other clients
    and ``/healthz`` do not notice it.
    """

    def __init__(self, cfg: ServerSettings) -> None:
        self.cfg = cfg
        self.per_address = Buckets(cfg.max_messages_per_s_per_address,
                                   2 * cfg.max_messages_per_s_per_address)
        self.open: dict[str, int] = {}

    def connection_bucket(self) -> Bucket:
        return Bucket(self.cfg.max_messages_per_s, 2 * self.cfg.max_messages_per_s)

    def admit(self, address: str) -> bool:
        if self.open.get(address, 0) >= self.cfg.max_connections_per_address:
            return False
        self.open[address] = self.open.get(address, 0) + 1
        return True

    def share(self, address: str) -> float:
        """An address's message rate divided among its open connections."""
        return self.cfg.max_messages_per_s_per_address / max(1, self.open.get(address, 1))

    def leave(self, address: str) -> None:
        n = self.open.get(address, 0) - 1
        if n > 0:
            self.open[address] = n
        else:
            self.open.pop(address, None)


async def serve_client(live: Live, ws: WebSocket, controller: bool, cfg: ServerSettings,
                       doorman: Doorman, address: str) -> None:
    """One accepted websocket connection: read controls, let the sender write."""
    client = Client(ws, controller, cfg.client_queue_bytes)
    send_task = asyncio.get_running_loop().create_task(sender(client))
    live.attach(client)
    bucket = doorman.connection_bucket()
    window = [time.monotonic(), 0.0]       # start and count of this second's messages

    def refuse(mid: Any, message: str) -> None:
        client.push("error", {"type": "error", "id": mid, "message": message})

    try:
        while not client.closed:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                break
            now = time.monotonic()
            if now - window[0] >= 1.0:
                window[:] = [now, 0.0]
            window[1] += 1
            if not bucket.take():
                await ws.close(WS_TOO_MANY, f"more than {cfg.max_messages_per_s:g} messages "
                               "a second")
                break
            if not doorman.per_address.take(address):
                # the address as a whole talks too fast: the connection over its share goes,
                # a quiet one (a teacher behind the same NAT) only loses this message
                if window[1] > doorman.share(address):
                    await ws.close(WS_TOO_MANY, "this address sends more than "
                                   f"{cfg.max_messages_per_s_per_address:g} messages a second")
                    break
                continue
            if controller:
                live.session.touch()
            text = msg.get("text")
            if text is None:
                refuse(None, "send controls as JSON text messages, not binary")
                continue
            if len(text) > cfg.max_message_bytes:
                refuse(None, f"message longer than {cfg.max_message_bytes} bytes")
                continue
            try:
                data = json.loads(text)
            except (ValueError, RecursionError):
                refuse(None, "not JSON: a control is {\"type\": \"set\"|\"mode\"|"
                       "\"speed\"|\"patch\", ...}")
                continue
            if not isinstance(data, dict) or not isinstance(data.get("type"), str):
                refuse(None, "a message is a JSON object with a string 'type'")
                continue
            kind = data["type"]
            mid = data.get("id")
            if not (mid is None or isinstance(mid, int | str)) or len(str(mid)) > 64:
                mid = None
            if kind == "seen":
                seq = data.get("seq")
                if isinstance(seq, int) and not isinstance(seq, bool):
                    client.last_seen = seq
                continue
            if kind == "ping":
                client.push("pong", {"type": "pong", "id": mid})
                continue
            if kind not in ("set", "mode", "speed", "patch"):
                refuse(mid, f"unknown message type {kind[:40]!r} (set, mode, speed, patch, "
                       "ping, seen)")
                continue
            if not client.controller:
                refuse(mid, "this connection only watches: controls need the session's token")
                continue
            if not client.allow_control(cfg.max_controls_per_s):
                refuse(mid, f"more than {cfg.max_controls_per_s:g} controls a second")
                continue
            await live.controls.put((client, data))
    except WebSocketDisconnect:
        pass
    finally:
        await live.detach(client)
        send_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await send_task
