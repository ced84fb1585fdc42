"""Live TwinCAT link over ADS (pyads): one sum read and one sum write per 40 ms action cycle.

Why sum commands by handle: a by-name access costs three ADS round trips (acquire handle, access,
release; pyads ``doc/documentation/connection.rst``), which most likely explains the paper's 13-17 ms per
read or write. Here every handle is acquired once in :meth:`AdsPlcLink.open`; each cycle is then exactly
one ``ADSIGRP_SUMUP_READ`` (0xF080) and one ``ADSIGRP_SUMUP_WRITE`` (0xF081) whose sub-requests address
the symbols by handle (``ADSIGRP_SYM_VALBYHND``), and the handles are released in :meth:`close`.
``access="by_name"`` keeps the slow by-name path as the benchmark baseline.

On Linux the pyads wheel carries its own in-process router: ``Connection.open`` adds the route itself; a
real PLC also needs a route back to this host (pyads ``doc/documentation/routing.rst``). Only one route per
target AMS NetId can exist per process (ROUTERERR_PORTALREADYINUSE, 1286).
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import Clock, PlcSample, SystemClock
from cdprl.hardware.safety import SYNC_TOL_M, AllowList, SafetyError, SafetyLimits
from cdprl.hardware.symbols import PlcSymbols, SymbolSpec

ADSIGRP_SYM_VALBYHND = 0xF005
ADSIGRP_SUMUP_READ = 0xF080
ADSIGRP_SUMUP_WRITE = 0xF081
_UDINT_MAX = 2**32 - 1


class PlcLinkError(CdprlError):
    """The PLC link failed (cannot open, timeout, dropped connection, ADS error)."""


def _pyads() -> Any:
    try:
        import pyads
    except ImportError:
        raise PlcLinkError("the live PLC link needs pyads (pip install 'cdprl[hardware]')") from None
    return pyads


def decode(spec: SymbolSpec, raw: bytes | memoryview, offset: int = 0) -> np.ndarray:
    """PLC bytes of ``spec`` at ``offset`` -> SI values (count,)."""
    return np.frombuffer(raw, dtype=spec.dtype, count=spec.count, offset=offset).astype(float) * spec.to_si


def encode(spec: SymbolSpec, values_si: Any) -> bytes:
    """SI values -> PLC bytes of ``spec`` (a scalar is repeated ``spec.count`` times)."""
    v = np.asarray(values_si, dtype=float)
    if v.shape != (spec.count,):
        v = np.full(spec.count, v) if v.ndim == 0 else np.broadcast_to(v, (spec.count,))
    v = v / spec.to_si
    if spec.kind == "UDINT":
        if not ((v >= 0.0) & (v <= float(_UDINT_MAX)) & (v == v.round())).all():  # NaN fails too
            raise ValueError(f"{spec.name}: UDINT value out of range: {values_si}")
        return v.astype("<u4").tobytes()
    return v.astype("<f8", copy=False).tobytes()


def _read_blocks(
    specs: Sequence[SymbolSpec],
) -> tuple[tuple[np.dtype, int, int, np.ndarray, tuple[tuple[str, int, int], ...]], ...]:
    """The sum read's payload (after one error code per symbol) as runs of consecutive symbols of one
    element type: (dtype, byte offset, element count, to_si per element, (name, first, end) per symbol)."""
    runs: list[tuple[np.dtype, int, list[float], list[tuple[str, int, int]]]] = []
    off = 4 * len(specs)
    for s in specs:
        if not runs or runs[-1][0] != s.dtype:
            runs.append((s.dtype, off, [], []))
        _, _, scale, fields = runs[-1]
        fields.append((s.name, len(scale), len(scale) + s.count))
        scale.extend([s.to_si] * s.count)
        off += s.size
    return tuple((dt, o, len(sc), np.array(sc), tuple(f)) for dt, o, sc, f in runs)


def sample_from_values(symbols: PlcSymbols, values: Mapping[str, np.ndarray], host_t_s: float) -> PlcSample:
    """Assemble a :class:`PlcSample` from decoded read-spec values keyed by symbol name."""
    s = symbols
    return PlcSample(
        t_s=float(values[s.plc_time][0]),
        cycle=int(values[s.cycle][0]),
        ref_len_m=values[s.ref_len],
        enc_len_m=values[s.enc_len],
        tension_n=values[s.tension],
        ref_pos_m=values[s.ref_pos],
        comp_cum_m=values[s.comp_cum],
        seq_ack=int(values[s.seq_ack][0]),
        host_t_s=host_t_s,
    )


class AdsPlcLink:
    """:class:`~cdprl.hardware.interfaces.PlcLink` over ADS.

    ``ip`` may be ``"host"`` or ``"host:port"`` (a loopback test server on a free port). Writes are limited
    to the fixed allow-list (``GVL_CDPR.aComp``, ``GVL_CDPR.nSeq``, or the aliases ``write_aliases`` gives
    for these two roles: ``{"comp": ..., "seq": ...}``); anything else raises ``SafetyError`` before any ADS
    call. Every written value is checked: the increment must be 3 finite values and is clipped to
    ``limits.max_step_m`` per axis (``limits``: the host's :class:`SafetyLimits`, the PLC's own limits or
    lower, never above), the sequence number must be a UDINT, and both travel together in one sum write (a
    sequence number alone would make the PLC latch a stale increment).
    """

    def __init__(
        self,
        net_id: str,
        ip: str,
        port: int = 851,
        symbols: PlcSymbols | None = None,
        *,
        timeout_ms: int = 30,
        access: str = "handles",
        clock: Clock | None = None,
        limits: SafetyLimits | None = None,
        write_aliases: Mapping[str, str] | None = None,
    ) -> None:
        if access not in ("handles", "by_name"):
            raise ValueError("access must be 'handles' or 'by_name'")
        if not 1 <= timeout_ms <= 1000:
            raise ValueError("timeout_ms must be in [1, 1000]")
        self.net_id, self.ip, self.port = net_id, ip, port
        self.symbols = symbols or PlcSymbols()
        self.timeout_ms, self.access = timeout_ms, access
        self.clock = clock or SystemClock()
        self.limits = limits or SafetyLimits()
        state = {x.name for x in (*self.symbols.read_specs(), *PlcSymbols().read_specs())}
        self.allow = AllowList.for_roles(self.symbols.comp, self.symbols.seq, write_aliases, forbidden=state)
        self.n_clipped = 0  # increments clipped to limits.max_step_m by the link
        self._read = self.symbols.read_specs()
        self._blocks = _read_blocks(self._read)
        self._write = {s.name: s for s in self.symbols.write_specs()}
        self._write_head = b""  # the sum write's sub-requests (aComp, nSeq by handle), built in open()
        self._conn: Any = None
        self._handles: dict[str, int] = {}
        self._sum_req: Any = None
        self.n_reads = self.n_writes = 0

    @property
    def target(self) -> str:
        return f"{self.ip} (AMS {self.net_id}:{self.port})"

    # ----------------------------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Connect, set the timeout, check the PLC answers and acquire every handle; fail fast."""
        if self._conn is not None:
            return
        pyads = _pyads()
        conn = pyads.Connection(self.net_id, self.port, self.ip)
        handles: dict[str, int] = {}
        try:
            conn.open()
            conn.set_timeout(self.timeout_ms)
            conn.read_state()  # no server: ADSError 6 at once; no answer: timeout after timeout_ms
            for spec in (*self._read, *self._write.values()):
                try:
                    handles[spec.name] = conn.get_handle(spec.name)
                except pyads.ADSError as exc:
                    msg = f"ADS {self.target}: cannot get a handle for {spec.name!r}: {str(exc).strip()}"
                    raise PlcLinkError(msg) from None
        except (pyads.ADSError, PlcLinkError) as exc:
            _close_quietly(conn, handles)
            if isinstance(exc, PlcLinkError):
                raise
            hint = " (another link to this AMS NetId is open in this process)" if exc.err_code == 1286 else ""
            raise PlcLinkError(f"ADS {self.target}: cannot open: {str(exc).strip()}{hint}") from None
        self._conn, self._handles = conn, handles
        self._sum_req = (pyads.structs.SAdsSumRequest * len(self._read))()
        for i, spec in enumerate(self._read):
            self._sum_req[i].iGroup = ADSIGRP_SYM_VALBYHND
            self._sum_req[i].iOffset = handles[spec.name]
            self._sum_req[i].size = spec.size
        self._write_head = b"".join(
            struct.pack("<3I", ADSIGRP_SYM_VALBYHND, handles[name], self._write[name].size)
            for name in (self.symbols.comp, self.symbols.seq)
        )

    def close(self) -> None:
        """Release the handles (best effort; the link may already be dead) and close the connection."""
        conn, self._conn = self._conn, None
        if conn is not None:
            _close_quietly(conn, self._handles)
        self._handles = {}

    def __enter__(self) -> AdsPlcLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------- cycle I/O

    def _require_open(self) -> Any:
        if self._conn is None:
            raise PlcLinkError(f"ADS {self.target}: link is not open")
        return self._conn

    def read_state(self) -> PlcSample:
        """One sum read of every state symbol (or, with ``access="by_name"``, one by-name read each)."""
        conn, pyads = self._require_open(), _pyads()
        try:
            if self.access == "by_name":
                values = {s.name: self._read_by_name(conn, pyads, s) for s in self._read}
            else:
                raw = conn.read_write(
                    ADSIGRP_SUMUP_READ, len(self._read), None, self._sum_req, None, False, False
                )
                values = self._parse_sum(bytes(raw))
        except pyads.ADSError as exc:
            raise PlcLinkError(f"ADS {self.target}: read failed: {str(exc).strip()}") from None
        self.n_reads += 1
        return sample_from_values(self.symbols, values, self.clock.now())

    def _read_by_name(self, conn: Any, pyads: Any, spec: SymbolSpec) -> np.ndarray:
        t = pyads.PLCTYPE_UDINT if spec.kind == "UDINT" else pyads.PLCTYPE_LREAL
        v = conn.read_by_name(spec.name, t * spec.count if spec.count > 1 else t)
        return np.atleast_1d(np.asarray(v, dtype=float)) * spec.to_si

    def _parse_sum(self, raw: bytes) -> dict[str, np.ndarray]:
        n = len(self._read)
        errors = struct.unpack_from(f"<{n}I", raw)
        if any(errors):
            bad = [(s.name, e) for s, e in zip(self._read, errors, strict=True) if e]
            raise PlcLinkError(f"ADS {self.target}: sum read errors {bad}")
        out = {}
        for dtype, off, count, to_si, fields in self._blocks:  # decode(spec, raw, off) for each spec
            v = np.frombuffer(raw, dtype=dtype, count=count, offset=off).astype(float) * to_si
            for name, a, b in fields:
                out[name] = v[a:b].copy()
        return out

    def write_compensation(self, values_m: np.ndarray, seq: int) -> None:
        """Write the compensation increment (3,) m and its sequence number in one sum write (nSeq last)."""
        self.write_symbols({self.symbols.comp: values_m, self.symbols.seq: seq})

    def _checked(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """The values to write, validated: exactly {aComp, nSeq}, a finite increment clipped to the step
        bound, a UDINT sequence number. Raises ``SafetyError`` before any ADS call."""
        self.allow.check(values)
        comp, seq = self.symbols.comp, self.symbols.seq
        if set(values) != {comp, seq}:
            raise SafetyError(
                f"{comp} and {seq} must be written together in one sum write, got {sorted(values)}"
            )
        v = np.asarray(values[comp], dtype=float)
        if v.shape != (3,) or not np.isfinite(v).all():
            raise SafetyError(f"{comp}: compensation must be 3 finite values, got {values[comp]!r}")
        lim = self.limits.max_step_m
        clipped = v
        if (np.abs(v) > lim + SYNC_TOL_M).any():  # 1 nm: the guard's (cum + step) - cum rounding
            clipped = np.clip(v, -lim, lim)
            self.n_clipped += 1
        n = values[seq]
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= int(n) <= _UDINT_MAX:
            raise SafetyError(f"{seq}: sequence number must be an integer in [0, {_UDINT_MAX}], got {n!r}")
        return {comp: clipped, seq: int(n)}

    def write_symbols(self, values: Mapping[str, Any]) -> None:
        """Write the compensation command (SI values) in one sum write, ``aComp`` before ``nSeq``.

        Raises ``SafetyError`` for any symbol outside the allow-list, a missing ``aComp`` or ``nSeq``, a
        non-finite increment or a bad sequence number, before touching the link.
        """
        values = self._checked(values)
        conn, pyads = self._require_open(), _pyads()
        specs: Sequence[SymbolSpec] = [self._write[name] for name in values]
        payload = [encode(s, values[s.name]) for s in specs]
        try:
            if self.access == "by_name":
                for s, data in zip(specs, payload, strict=True):
                    t = pyads.PLCTYPE_UDINT if s.kind == "UDINT" else pyads.PLCTYPE_LREAL
                    v = np.frombuffer(data, dtype=s.dtype).tolist()
                    conn.write_by_name(s.name, v if s.count > 1 else v[0], t * s.count if s.count > 1 else t)
            else:  # specs are (aComp, nSeq): the order _checked() gives
                buf = bytearray(self._write_head + b"".join(payload))
                raw = bytes(conn.read_write(ADSIGRP_SUMUP_WRITE, len(specs), None, buf, None, False, False))
                errors = struct.unpack_from(f"<{len(specs)}I", raw)
                if any(errors):
                    raise PlcLinkError(f"ADS {self.target}: sum write errors {list(errors)}")
        except pyads.ADSError as exc:
            raise PlcLinkError(f"ADS {self.target}: write failed: {str(exc).strip()}") from None
        self.n_writes += 1


def _close_quietly(conn: Any, handles: Mapping[str, int]) -> None:
    """Release ``handles`` and close ``conn``, ignoring a dead link (the PLC frees handles with the route)."""
    for h in handles.values():
        try:
            conn.release_handle(h)
        except Exception:
            break
    try:
        conn.close()
    except Exception:
        pass
