"""The PLC symbol contract: GVL names, IEC types and units, shared by the live ADS link, the emulated PLC
and the TwinCAT Scope log convention.

The PLC program (TwinCAT 3, 2 ms task) is expected to declare, in ``GVL_CDPR``::

    aRefLen  : ARRAY [1..8] OF LREAL;  // reference cable lengths incl. compensation, mm      (PLC writes)
    aEncLen  : ARRAY [1..8] OF LREAL;  // encoder cable lengths, mm                            (PLC writes)
    aTension : ARRAY [1..8] OF LREAL;  // cable tensions, N                                    (PLC writes)
    nCycle   : UDINT;                  // task cycle counter                                   (PLC writes)
    fPlcTime : LREAL;                  // PLC time, s (nCycle * 0.002 or task time)            (PLC writes)
    aRefPos  : ARRAY [1..3] OF LREAL;  // reference platform position p_r, mm                  (PLC writes)
    aCompCum : ARRAY [1..3] OF LREAL;  // compensation currently applied, act_cum + act^i, mm  (PLC writes)
    nSeqAck  : UDINT;                  // last latched compensation sequence number            (PLC writes)
    aComp    : ARRAY [1..3] OF LREAL;  // compensation increment act_t for the next action, mm (host writes;
                                       //   the PLC resets it to 0 when it latches it)
    nSeq     : UDINT;                  // sequence number of aComp; a change latches it         (host writes)

The host may write ``aComp`` and ``nSeq`` only (:data:`cdprl.hardware.safety.WRITABLE`), both in one sum
write; the PLC's own checks of these values are listed in :mod:`cdprl.hardware.emulated_plc`, against the
program's constant limits :data:`cdprl.hardware.safety.PLC_LIMITS` (per action 0.3 mm, per 40 ms 0.6 mm,
cumulative 30 mm; per axis), which nothing the host writes can change.

Lengths are in mm on the PLC (TwinCAT motion convention); ``length_unit_m`` converts at the boundary.
Scope View records array elements under their SymbolName with 1-based indices, e.g.
``GVL_CDPR.aRefLen[3]``; :func:`element` builds those names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ADS data-type ids (ADST_*) and the numpy dtype of one element
_ADST_REAL64 = 5
_ADST_UINT32 = 19
_KINDS: dict[str, tuple[int, str, str]] = {  # kind -> (ads type, IEC name, numpy dtype)
    "LREAL": (_ADST_REAL64, "LREAL", "<f8"),
    "UDINT": (_ADST_UINT32, "UDINT", "<u4"),
}
_DTYPES = {kind: np.dtype(dt) for kind, (_, _, dt) in _KINDS.items()}


@dataclass(frozen=True)
class SymbolSpec:
    """One PLC symbol: its name, element type and count, and the factor from PLC units to SI."""

    name: str
    kind: str  # "LREAL" | "UDINT"
    count: int  # 1 for a scalar, n for ARRAY [1..n]
    to_si: float = 1.0  # SI value = PLC value * to_si

    @property
    def dtype(self) -> np.dtype:
        return _DTYPES[self.kind]

    @property
    def size(self) -> int:
        """Size in bytes on the PLC."""
        return self.dtype.itemsize * self.count

    @property
    def ads_type(self) -> int:
        return _KINDS[self.kind][0]

    @property
    def iec_type(self) -> str:
        base = _KINDS[self.kind][1]
        return base if self.count == 1 else f"ARRAY [1..{self.count}] OF {base}"


def element(name: str, index: int) -> str:
    """Scope/TwinCAT name of array element ``index`` (1-based): ``element("GVL.a", 1) == "GVL.a[1]"``."""
    return f"{name}[{index}]"


@dataclass(frozen=True)
class PlcSymbols:
    """Symbol names of the CDPR PLC program (defaults: the ``GVL_CDPR`` layout above)."""

    n_cables: int = 8
    ref_len: str = "GVL_CDPR.aRefLen"
    enc_len: str = "GVL_CDPR.aEncLen"
    tension: str = "GVL_CDPR.aTension"
    cycle: str = "GVL_CDPR.nCycle"
    plc_time: str = "GVL_CDPR.fPlcTime"
    ref_pos: str = "GVL_CDPR.aRefPos"
    comp_cum: str = "GVL_CDPR.aCompCum"
    seq_ack: str = "GVL_CDPR.nSeqAck"
    comp: str = "GVL_CDPR.aComp"
    seq: str = "GVL_CDPR.nSeq"
    length_unit_m: float = 1e-3  # PLC lengths are mm

    def read_specs(self) -> tuple[SymbolSpec, ...]:
        """Symbols read once per action cycle (one sum read), in this order."""
        n, u = self.n_cables, self.length_unit_m
        return (
            SymbolSpec(self.cycle, "UDINT", 1),
            SymbolSpec(self.plc_time, "LREAL", 1),
            SymbolSpec(self.ref_len, "LREAL", n, u),
            SymbolSpec(self.enc_len, "LREAL", n, u),
            SymbolSpec(self.tension, "LREAL", n),
            SymbolSpec(self.ref_pos, "LREAL", 3, u),
            SymbolSpec(self.comp_cum, "LREAL", 3, u),
            SymbolSpec(self.seq_ack, "UDINT", 1),
        )

    def write_specs(self) -> tuple[SymbolSpec, ...]:
        """Symbols written once per action cycle (one sum write), in this order: ``nSeq`` last, so a
        PLC that processes the sub-writes in order never sees a new sequence number with an old value."""
        return (SymbolSpec(self.comp, "LREAL", 3, self.length_unit_m), SymbolSpec(self.seq, "UDINT", 1))

    def all_specs(self) -> tuple[SymbolSpec, ...]:
        return self.read_specs() + self.write_specs()
