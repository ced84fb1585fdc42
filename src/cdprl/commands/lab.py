"""``cdprl lab ACTION``: the hardware stage (paper §4).

``cdprl lab record --config CFG --out ROOT [--shard K --shards N]`` records the experiment's behaviour
episodes through the emulated lab (PLC over loopback ADS, 40 ms policy loop, Vicon recorder) into the
recording layout of :mod:`cdprl.lab.recordings`.

``cdprl lab dataset --config CFG --recordings ROOT ... --out FILE.h5 --report CSV`` matches every episode's
timelines (§4.2) and writes the experiment dataset; unmatched episodes are listed in the report, not kept.
ROOT may be an emulated recording folder or a real lab's export folder (``lab.replay_dir``).

``cdprl lab evaluate --config CFG --controller C [--policy DIR | --dataset FILE.h5] --seed S --out DIR``
runs the test line
through the PLC link and writes its recording, ``series.csv`` and ``metrics.json``.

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

from cdprl.commands.common import add_config_argument, check_outputs, policy_files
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
    _add_record(sub)


def _add_record(sub) -> None:
    r = sub.add_parser("record", help="record the behaviour episodes through the emulated lab")
    add_config_argument(r)
    r.add_argument("--out", required=True, help="recording folder (layout root)")
    r.add_argument("--shard", type=int, default=0)
    r.add_argument("--shards", type=int, default=1)
    r.add_argument(
        "--set-timing-adjustment",
        choices=("true", "false"),
        default=None,
        help="override lab.timing_adjustment",
    )
    r.add_argument("--no-progress", action="store_true")
    d = sub.add_parser("dataset", help="timeline matching + the experiment dataset from recordings")
    add_config_argument(d)
    d.add_argument("--recordings", nargs="+", required=True, help="recording folders (layout roots)")
    d.add_argument("--out", required=True, help="dataset HDF5 to write")
    d.add_argument("--report", required=True, help="match report CSV to write")
    e = sub.add_parser("evaluate", help="the test line through the PLC link")
    add_config_argument(e)
    e.add_argument("--controller", required=True, help="open_loop | open_loop_tension | calibrated | drl")
    e.add_argument("--policy", default=None, help="policy folder (drl)")
    e.add_argument("--dataset", default=None, help="experiment dataset (calibrated: m* is fitted to it)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--label", default=None)
    e.add_argument("--out", required=True, help="output folder")
    e.add_argument("--prov", help="provenance sidecar (JSON) to write")


def _config(args: argparse.Namespace) -> dict:
    from cdprl.commands.common import read_config

    cfg = read_config(args.config)
    flag = getattr(args, "set_timing_adjustment", None)
    if flag is not None:
        cfg["lab"]["timing_adjustment"] = flag == "true"
    return cfg


def _record(args: argparse.Namespace) -> int:
    from cdprl.lab.record import record_shard

    cfg = _config(args)
    check_outputs(folders=[args.out])
    if cfg["lab"]["source"] != "emulated":
        raise CdprlError(
            f"lab.source is '{cfg['lab']['source']}': 'lab record' runs the emulated lab; for a real lab "
            "put its exports in lab.replay_dir (source replay), see README 'Hardware stage'"
        )
    if not 0 <= args.shard < args.shards:
        raise CdprlError(f"--shard {args.shard}: must be in [0, {args.shards})")
    print(json.dumps(record_shard(cfg, args.out, args.shard, args.shards, progress=not args.no_progress)))
    return 0


def _dataset(args: argparse.Namespace) -> int:
    from cdprl.lab.build import build_dataset

    cfg = _config(args)
    check_outputs(files=[args.out, args.report])
    print(json.dumps(build_dataset(cfg, args.recordings, args.out, args.report)))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from cdprl.lab.testline import evaluate_testline

    cfg, label = _config(args), args.label or args.controller
    check_outputs(folders=[args.out], files=[args.prov])
    m = evaluate_testline(cfg, args.controller, args.policy, label, args.seed, args.out, args.dataset)
    if args.prov:
        from cdprl.provenance import write_sidecar

        inputs = policy_files(args.policy) + ([args.dataset] if args.dataset else [])
        extra = {"controller": args.controller, "label": label}
        write_sidecar(args.prov, "lab_evaluate", cfg, inputs=inputs, seed=args.seed, extra=extra)
    print(json.dumps({k: m[k] for k in ("controller", "seed", "end_mm", "rms_mm")}))
    return 0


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


ACTIONS: dict[str, Callable[[argparse.Namespace], int]] = {
    "match": _match,
    "record": _record,
    "dataset": _dataset,
    "evaluate": _evaluate,
}


def main(args: argparse.Namespace) -> int:
    return ACTIONS[args.action](args)
