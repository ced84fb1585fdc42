"""``cdprl lab ACTION``: the hardware stage; ``match`` now, ``record``, ``dataset``, ``evaluate`` later.

``cdprl lab match --plc PLC.csv --mocap MOCAP.csv [--json]`` relates the PLC log's clock to the
motion-capture log's clock with the paper's timeline matching (§4.2): t_mocap = t_plc + offset_s.
The PLC file is a TwinCAT Scope View CSV export; the platform position is read from the channels
``GVL_CDPR.aRefPos[1..3]`` (mm) unless ``--plc-pos-symbols`` names others. The mocap file is a Nexus CSV
(Trajectories) or a C3D file; ``--marker`` picks a marker (default: the only one; ``centroid`` = the mean
of all markers). A failed match exits 1 with one line saying why.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from cdprl.errors import CdprlError


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    m = sub.add_parser("match", help="timeline matching of a PLC Scope CSV and a Nexus CSV / C3D log")
    m.add_argument("--plc", required=True, help="TwinCAT Scope View CSV export")
    m.add_argument("--mocap", required=True, help="Vicon Nexus CSV (Trajectories) or C3D file")
    m.add_argument("--marker", default=None, help="Subject:Marker (default: the only marker; 'centroid')")
    m.add_argument(
        "--plc-pos-symbols",
        default=None,
        help="comma-separated SymbolNames of the x, y, z position (default GVL_CDPR.aRefPos[1..3])",
    )
    m.add_argument(
        "--plc-pos-unit", choices=("mm", "m"), default="mm", help="unit when the Scope Unit is empty"
    )
    m.add_argument("--max-cost-mm", type=float, default=1.0, help="reject a match above this cost (1 mm)")
    m.add_argument("--rotation", action="store_true", help="estimate a rotation between the frames first")
    m.add_argument("--drift", action="store_true", help="fit clock drift over the whole log")
    m.add_argument("--json", action="store_true", help="print one JSON object")


def _match(args: argparse.Namespace) -> int:
    from cdprl.hardware.match import MatchConfig, match_timelines
    from cdprl.hardware.replay import read_mocap, read_plc_positions
    from cdprl.hardware.symbols import PlcSymbols

    names = None
    if args.plc_pos_symbols:
        names = [n.strip() for n in args.plc_pos_symbols.split(",")]
    symbols = PlcSymbols(length_unit_m=1e-3 if args.plc_pos_unit == "mm" else 1.0)
    plc_t, plc_p = read_plc_positions(args.plc, names, symbols)
    mocap = read_mocap(args.mocap, args.marker)
    cfg = MatchConfig(max_cost_mm=args.max_cost_mm, rotation=args.rotation, drift=args.drift)
    try:
        res = match_timelines(plc_t, plc_p, mocap.t_s, mocap.position_m, cfg)
    except CdprlError as exc:
        raise CdprlError(f"{args.mocap}: {exc}") from None
    out = {**res.to_dict(), "plc": str(args.plc), "mocap": str(args.mocap), "marker": mocap.name}
    if args.json:
        print(json.dumps(out))
    else:
        for k in ("ok", "offset_ms", "cost_mm", "c1_s", "drift_ppm"):
            print(f"{k} = {out[k]}")
    sys.stdout.flush()
    if not res.ok:
        raise CdprlError(f"{args.plc} vs {args.mocap}: timeline match failed: {res.reason}")
    return 0


ACTIONS: dict[str, Callable[[argparse.Namespace], int]] = {"match": _match}


def main(args: argparse.Namespace) -> int:
    return ACTIONS[args.action](args)
