"""An emulated TwinCAT PLC: a :class:`PlantStepper` behind a 2 ms task, served over real ADS (loopback).

The server is pyads' ``AdsTestServer`` with an ``AdvancedHandler`` holding every symbol of
:class:`PlcSymbols` (an unregistered name would otherwise kill the server's client thread: docs/design.md
§6). The handler subclass adds what a real TwinCAT runtime does and the stock test server does not:

* sum read/write sub-requests addressed by handle (``ADSIGRP_SYM_VALBYHND``);
* every ADS request is served atomically with respect to a PLC cycle (one lock shared with the task);
  before serving it the handler publishes the outputs of the last cycle run, so a request always sees the
  state of the cycle it falls in (the outputs of cycles no request sees are never encoded, unless a
  client holds an ADS notification on one of them: then every cycle publishes, as TwinCAT does);
* an unknown symbol answers ADS error 1808 (symbol not found) instead of killing the connection.

PLC program contract (what the real TwinCAT program must do the same way), each 2 ms cycle c = 1, 2, ...:

1. if ``nSeq`` changed: ``nSeqAck := nSeq`` and the increment ``aComp`` is taken, when depends on ``latch``:
   * ``"boundary"`` (paper §3.2, the action-execution time adjustment): it waits for the next action
     boundary (the first cycle of an action cycle, c = 20 j + 1) and is executed over that whole cycle;
   * ``"immediate"`` (no adjustment): the rest of the running increment is folded into act_cum at once and
     the new increment starts in this cycle;
2. segment i = 1..20 of the running increment: compensation = act_cum + act_t * i / 20 (eq. 16-17); after
   the 20th segment act_t is folded into act_cum;
3. the window interlock (below) on the compensation;
4. step the plant (``PlantStepper.step(t, compensation)``), publish ``aRefLen``, ``aEncLen``,
   ``aTension``, ``aRefPos``, ``aCompCum``, ``fPlcTime`` and ``nCycle``.

No new ``nSeq`` = no new increment: the PLC holds the compensation it has.

Interlocks (the PLC enforces the compensation limits itself; the host's :class:`SafetyGuard` is a second
line, never the only one). The limits are the program's constants, :data:`PLC_LIMITS` (max_step 0.3 mm,
max_window 0.6 mm, max_cum 30 mm per axis); nothing the host writes and no config value changes them
(``limits`` may only make a stricter program). In step 1:

* a latched ``aComp`` that is not finite is refused: nothing of it is applied (``nSeqAck`` still follows
  ``nSeq``, so the host sees the command was processed), counted in ``rejected``;
* each axis of the increment is clipped to |act_t| <= max_step (compared in PLC units, mm, with the same
  1 nm tolerance);
* when an increment starts, it is reduced so that act_cum + act_t stays within |.| <= max_cum (1 nm
  tolerance for the m/mm rounding), counted in ``clamped``; a PLC already beyond the bound only moves back;
* ``aComp`` is reset to 0 once latched (the PLC consumes it), so a new ``nSeq`` written alone applies
  nothing instead of repeating the previous increment.

In step 3, in every latch mode and whoever writes: the compensation of a cycle differs by at most
max_window from that of each of the 20 cycles before it (40 ms; 1 nm tolerance). A compensation beyond is
cut to the nearest allowed value and the rest of the running increment is dropped (act_cum := that value),
counted in ``window_clipped``; the host sees it in ``aCompCum``. Without this a client bumping ``nSeq``
every 2 ms moved 6 mm per 40 ms in the ``immediate`` latch. An honest host (one command of at most max_step
per action cycle, ADS times below one action cycle) never meets it: at most two of its commands start
within 40 ms, so the compensation moves at most 2 x max_step there, and its commands run unchanged.
"""

from __future__ import annotations

import itertools
import struct
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from cdprl.hardware.ads_link import ADSIGRP_SYM_VALBYHND, decode, encode
from cdprl.hardware.interfaces import Clock, PlantStepper, PlcLog, SystemClock
from cdprl.hardware.safety import PLC_LIMITS, SYNC_TOL_M, PlcLimits
from cdprl.hardware.symbols import PlcSymbols, SymbolSpec

ADSERR_DEVICE_SYMBOLNOTFOUND = 1808
REQUEST_HISTORY = 1000  # AMS requests the test server keeps (the last ones; about 2.5 episodes)
_UDINT = struct.Struct("<I")
_LREAL = struct.Struct("<d")
_net_ids = itertools.count(0)


def _handler_class() -> type:
    """Build the handler subclass lazily (pyads is an optional dependency)."""
    from pyads.testserver import AdvancedHandler
    from pyads.testserver.handler import AmsResponseData

    class PlcHandler(AdvancedHandler):
        def __init__(self, lock: threading.Lock, publish: Callable[[], None]) -> None:
            super().__init__()
            self.lock = lock
            self.publish = publish  # writes the last cycle's outputs into the variables (under the lock)
            self.watched: tuple[Any, ...] = ()  # published variables (ADS notifications checked on them)
            self.notified = False  # a client holds a notification on a published variable
            self.n_requests = 0
            self.dropped = False  # True: answer nothing (a pulled cable); the client times out
            self._by_handle: dict[int, Any] = {}

        def add_variable(self, var: Any) -> None:
            super().add_variable(var)
            self._by_handle[var.handle] = var

        def get_variable_by_handle(self, handle: int) -> Any:
            """The variable of ``handle`` (a dict look-up; the stock handler scans every variable)."""
            try:
                return self._by_handle[handle]
            except KeyError:
                raise KeyError(f"no variable with handle {handle}") from None

        def handle_request(self, request: Any) -> Any:
            with self.lock:
                if self.dropped:
                    return None  # the server thread then sends no response
                self.n_requests += 1
                self.publish()
                try:
                    return super().handle_request(request)
                except KeyError:
                    state = struct.unpack("<H", request.ams_header.state_flags)[0] | 0x0001
                    err = struct.pack("<I", ADSERR_DEVICE_SYMBOLNOTFOUND)
                    return AmsResponseData(struct.pack("<H", state), err, err)
                finally:
                    self.notified = any(v.notifications for v in self.watched)

        def get_variable_by_indices(self, index_group: int, index_offset: int) -> Any:
            if index_group == ADSIGRP_SYM_VALBYHND:  # sum sub-request by handle
                return self.get_variable_by_handle(index_offset)
            return super().get_variable_by_indices(index_group, index_offset)

    return PlcHandler


class EmulatedPlc:
    """The PLC task (2 ms) and its ADS server on 127.0.0.1 (port 0 = a free port).

    ``realtime=True`` runs the task in a thread paced by ``clock``; ``realtime=False`` runs cycles only
    when :meth:`run_cycles` is called (deterministic tests). ``observers`` are called each cycle with
    (t_s, pose (6,)) — e.g. :meth:`MocapRecorder.observe`. Each instance gets its own AMS NetId
    (127.0.a.b.1.1), since a process can hold one route per NetId.
    """

    def __init__(
        self,
        stepper: PlantStepper,
        symbols: PlcSymbols | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        realtime: bool = True,
        clock: Clock | None = None,
        segments: int = 20,
        observers: tuple[Callable[[float, np.ndarray], None], ...] = (),
        record: bool = True,
        latch: str = "immediate",
        limits: PlcLimits | None = None,
    ) -> None:
        if host not in ("127.0.0.1", "localhost"):
            raise ValueError("the emulated PLC serves loopback only")
        if latch not in ("immediate", "boundary"):
            raise ValueError("latch must be 'immediate' or 'boundary'")
        self.latch = latch
        self.limits = limits or PLC_LIMITS
        self.limits.check_within(PLC_LIMITS)
        self.rejected = 0  # latched commands refused (non-finite aComp)
        self.clamped = 0  # increments reduced to keep the cumulative compensation within max_cum
        self.window_clipped = 0  # cycles whose compensation the window interlock cut (step 3)
        self.stepper, self.symbols = stepper, symbols or PlcSymbols()
        self.dt_s = float(stepper.dt_s)
        self.host, self._port, self.realtime = host, port, realtime
        self.clock = clock or SystemClock()
        self.segments, self.observers, self.record = segments, observers, record
        k = next(_net_ids)
        self.net_id = f"127.0.{k // 250}.{k % 250 + 2}.1.1"
        self.lock = threading.Lock()
        self.cycle = 0
        self.overruns = 0  # cycles started more than one period late
        self.max_late_s = 0.0
        self._cum = np.zeros(3)
        self._inc = np.zeros(3)
        self._seg = 0
        self._last_seq = 0
        self._pending: np.ndarray | None = None
        self._win = np.zeros((segments, 3))  # compensation of the last `segments` cycles (ring, by cycle)
        self._unpublished: tuple[Any, np.ndarray, float, int] | None = None  # (out, comp, t, cycle)
        self._hist: list[tuple] = []
        self._server: Any = None
        self._handler: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._vars: dict[str, Any] = {}
        self._specs: dict[str, SymbolSpec] = {s.name: s for s in self.symbols.all_specs()}
        s = self.symbols
        pub = [self._specs[name] for name in (s.ref_len, s.enc_len, s.tension, s.ref_pos, s.comp_cum)]
        self._pub_counts = tuple(p.count for p in pub)
        self._pub_scale = np.concatenate([np.full(p.count, p.to_si) for p in pub])
        ends = np.cumsum([p.size for p in pub]).tolist()
        self._pub_slices = tuple((p.name, b - p.size, b) for p, b in zip(pub, ends, strict=True))

    # ----------------------------------------------------------------------------------- lifecycle

    @property
    def port(self) -> int:
        return self._port

    @property
    def ip(self) -> str:
        """Client target ``"127.0.0.1:PORT"`` for :class:`AdsPlcLink`."""
        return f"{self.host}:{self._port}"

    @property
    def n_requests(self) -> int:
        """ADS requests served so far."""
        return 0 if self._handler is None else int(self._handler.n_requests)

    def start(self) -> EmulatedPlc:
        """Register every symbol, start the server, run the first cycle, start the task thread."""
        from pyads.testserver import AdsTestServer, PLCVariable

        self._handler = _handler_class()(self.lock, self._publish)
        for spec in self._specs.values():
            var = PLCVariable(spec.name, bytes(spec.size), spec.ads_type, spec.iec_type)
            self._handler.add_variable(var)
            self._vars[spec.name] = var
        s = self.symbols
        published = (s.ref_len, s.enc_len, s.tension, s.ref_pos, s.comp_cum, s.plc_time, s.cycle)
        self._handler.watched = tuple(self._vars[name] for name in published)
        self._server = AdsTestServer(
            handler=self._handler, ip_address=self.host, port=self._port, logging=False
        )
        self._server.request_history = deque(maxlen=REQUEST_HISTORY)  # pyads keeps every packet
        self._port = int(self._server.server.getsockname()[1])
        self._server.server.listen(5)  # listen now: the server thread only listens once it runs (a race)
        self._server.start()
        self.run_cycles(1)
        if self.realtime:
            self._thread = threading.Thread(target=self._task, name="emulated-plc-task", daemon=True)
            self._thread.start()
        return self

    def load(
        self, stepper: PlantStepper, observers: tuple[Callable[[float, np.ndarray], None], ...] = ()
    ) -> None:
        """Restart the motion program on a new plant (the next episode), keeping the ADS server and the
        sequence numbering; runs its first cycle. Only with ``realtime=False``."""
        if self.realtime:
            raise RuntimeError("load() needs realtime=False")
        if float(stepper.dt_s) != self.dt_s:
            raise ValueError(f"stepper dt_s {stepper.dt_s} differs from the PLC cycle {self.dt_s}")
        with self.lock:
            self.stepper, self.observers = stepper, observers
            self.cycle, self._seg, self._pending, self._unpublished = 0, 0, None, None
            self._cum, self._inc = np.zeros(3), np.zeros(3)
            self._win = np.zeros((self.segments, 3))
            self._hist = []
        self.run_cycles(1)

    def stop(self) -> None:
        """Stop the task thread and the server."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.drop_link()

    def drop_link(self) -> None:
        """Stop answering and close the ADS server (a pulled cable): from this call on no request is served;
        the PLC task keeps running and holding its compensation."""
        if self._handler is not None:
            with self.lock:
                self._handler.dropped = True
        srv, self._server = self._server, None
        if srv is not None:
            srv.close()

    def __enter__(self) -> EmulatedPlc:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----------------------------------------------------------------------------------- the task

    def _task(self) -> None:
        next_t = self.clock.now()
        while not self._stop.is_set():
            next_t += self.dt_s
            wait = next_t - self.clock.now()
            if wait > 0:
                self._stop.wait(wait)
            else:
                self.max_late_s = max(self.max_late_s, -wait)
                if -wait > self.dt_s:
                    self.overruns += 1
                    next_t = self.clock.now()  # resync instead of bursting through missed cycles
            self.run_cycles(1)

    def read_symbol(self, name: str) -> np.ndarray:
        """Current value of a PLC symbol in SI, read inside the PLC (not over ADS): for inspection."""
        with self.lock:
            self._publish()
            return self._get(name)

    def _get(self, name: str) -> np.ndarray:
        return decode(self._specs[name], self._vars[name].value)

    def _set(self, name: str, values: Any) -> None:
        self._vars[name].write(encode(self._specs[name], values))

    def _publish(self) -> None:
        """Write the outputs of the last cycle run into the PLC variables (once; call under the lock)."""
        if self._unpublished is None:
            return
        out, comp, t, cycle = self._unpublished
        self._unpublished = None
        s = self.symbols
        arrays = (out.ref_len_m, out.enc_len_m, out.tension_n, out.ref_pos_m, comp)
        if all(np.shape(a) == (n,) for a, n in zip(arrays, self._pub_counts, strict=True)):
            # one division and one conversion for the five arrays: the bytes encode() gives each
            raw = (np.concatenate(arrays, dtype=float) / self._pub_scale).astype("<f8", copy=False).tobytes()
            for name, a, b in self._pub_slices:
                self._vars[name].write(raw[a:b])
        else:  # a scalar broadcast, or a wrong shape for encode() to refuse
            for name, a in zip((s.ref_len, s.enc_len, s.tension, s.ref_pos, s.comp_cum), arrays, strict=True):
                self._set(name, a)
        self._vars[s.plc_time].write(_LREAL.pack(t))
        self._vars[s.cycle].write(_UDINT.pack(cycle % 2**32))

    def _take_comp(self) -> np.ndarray:
        """The latched ``aComp`` (SI), checked and clipped to the step bound; resets ``aComp`` to 0."""
        spec = self._specs[self.symbols.comp]
        raw = np.frombuffer(self._vars[spec.name].value, dtype=spec.dtype, count=spec.count).astype(float)
        self._vars[spec.name].write(bytes(spec.size))  # consumed: a bare nSeq applies nothing
        if not np.all(np.isfinite(raw)):
            self.rejected += 1
            return np.zeros(3)
        lim = self.limits.max_step_m / spec.to_si  # PLC units, as the host encodes its bound
        if np.any(np.abs(raw) > lim + SYNC_TOL_M / spec.to_si):  # 1 nm tolerance for rounding
            raw = np.clip(raw, -lim, lim)
        return raw * spec.to_si

    def _bounded(self, inc: np.ndarray) -> np.ndarray:
        """``inc`` reduced so that act_cum + inc stays within max_cum (a PLC beyond it only moves back)."""
        lim = self.limits.max_cum_m
        end = self._cum + inc
        over = np.abs(end) > lim + SYNC_TOL_M
        if not np.any(over):
            return inc
        self.clamped += 1
        bounded = np.clip(end, -lim, lim) - self._cum
        back = np.where(
            np.abs(self._cum) > lim, np.where(np.sign(inc) == np.sign(self._cum), 0.0, inc), bounded
        )
        return np.where(over, back, inc)

    def _windowed(self, comp: np.ndarray) -> np.ndarray:
        """``comp`` within max_window of the compensation of each of the last ``segments`` cycles; a cut
        ends the running increment there (its rest is dropped). Call under the lock."""
        w, lim = self._win, self.limits.max_window_m
        if np.abs(comp - w).max() <= lim + SYNC_TOL_M:  # 1 nm tolerance for rounding
            return comp
        self.window_clipped += 1
        comp = np.clip(comp, w.max(axis=0) - lim, w.min(axis=0) + lim)
        self._cum, self._inc, self._seg = comp, np.zeros(3), 0
        return comp

    def run_cycles(self, n: int) -> None:
        """Run ``n`` PLC cycles now (each under the ADS lock).

        A cycle's outputs are encoded into the ADS variables when the next request (or
        :meth:`read_symbol`) comes, not in the cycle: no client can tell the difference, and the 2 ms task
        then costs the plant step and a few small array operations.
        """
        s = self.symbols
        seq_var = self._vars[s.seq]
        for _ in range(n):
            with self.lock:
                seq = _UDINT.unpack_from(seq_var.value)[0]  # nSeq: the host writes it, unscaled
                if seq != self._last_seq:
                    self._last_seq = seq
                    self._set(s.seq_ack, seq)
                    new = self._take_comp()
                    if self.latch == "immediate":
                        self._cum = self._cum + self._inc  # the unfinished increment completes at once
                        self._inc, self._seg = self._bounded(new), 0
                    else:  # executed from the next action boundary on (a newer command replaces it)
                        self._pending = new
                if self._pending is not None and self.cycle % self.segments == 0:
                    # at a boundary the running increment has finished (folded after its 20th segment)
                    self._inc, self._seg, self._pending = self._bounded(self._pending), 0, None
                self._seg = min(self._seg + 1, self.segments)
                comp = self._windowed(self._cum + self._inc * (self._seg / self.segments))
                if self._seg == self.segments:
                    self._cum, self._inc, self._seg = comp, np.zeros(3), 0
                self._win[self.cycle % self.segments] = comp
                self.cycle += 1
                t = self.cycle * self.dt_s
                out = self.stepper.step(t, comp)
                self._unpublished = (out, comp, t, self.cycle)
                if self._handler.notified:  # a notification client sees every cycle
                    self._publish()
            pose = np.asarray(out.pose, dtype=float)
            for obs in self.observers:
                obs(t, pose)
            if self.record:
                self._hist.append(
                    (
                        t,
                        self.cycle,
                        out.ref_len_m,
                        out.enc_len_m,
                        out.tension_n,
                        out.ref_pos_m,
                        pose,
                        comp,
                        self._last_seq,
                    )
                )

    # ----------------------------------------------------------------------------------- history

    def history(self) -> tuple[PlcLog, np.ndarray]:
        """Everything the task published so far as a :class:`PlcLog`, plus the true poses (N, 6)."""
        h = list(self._hist)
        if not h:
            raise RuntimeError("nothing recorded (record=False or not started)")
        cols = list(zip(*h, strict=True))
        log = PlcLog(
            t_s=np.array(cols[0]),
            cycle=np.array(cols[1], dtype=np.int64),
            ref_len_m=np.array(cols[2]),
            enc_len_m=np.array(cols[3]),
            tension_n=np.array(cols[4]),
            ref_pos_m=np.array(cols[5]),
            comp_cum_m=np.array(cols[7]),
            seq_ack=np.array(cols[8], dtype=np.int64),
        )
        return log, np.array(cols[6])
