"""``cdprl lab evaluate``: the test line (0,0,0) -> (0.5, 1, 1) m through the PLC link (paper §4.3-4.5).

Controllers: ``open_loop`` and ``open_loop_tension`` (no policy; the tension-distribution form
pre-compensates cable stretch on the nominal model), ``drl`` (open-loop base + the experiment policy in
the 40 ms loop, eq. 16-17) and ``calibrated``, a baseline beyond the paper: eq. (15) without noise,
act = m* dx_ref, with the three coefficients m* fitted by least squares to the experiment dataset
(:func:`fit_compensation`) — what a 3-parameter calibration learns from the same recordings. Each run
is recorded in the lab layout (:mod:`cdprl.lab.recordings`) and
scored the way a lab scores it: the Vicon log matched to the Scope log (§4.2), errors = Vicon - reference.
The ``drl`` controller takes experiment policies only, of the lab robot's observation
(:func:`cdprl.evaluate.check_policy`).

Series (CSV, Scope samples during move and hold, PLC clock): t_s, ref_{x,y,z}_m, vicon_*, true_* (the
plant's pose; emulation only), comp_* (compensation applied, aCompCum), and the position estimates of
Fig. 11: fk_* (forward kinematics of the encoder lengths on the nominal model), fk_elastic_* (the same
lengths lengthened by the measured tension over the nominal stiffness, relative to the start), drl_*
(reference + cumulative compensation).

Metrics: end-point error per axis and its norm (Vicon minus reference, mean over the last ``END_WINDOW_S``
of the hold), the RMS and the largest error along the move; ``true_`` versions from the plant's pose.
``terminated`` is 1 when a guard of :func:`cdprl.rollout.guard_violation` (slack cable, over-tension,
left the workspace) trips anywhere in the recording, judged as a lab would from the load cells and the
matched Vicon log (``reason`` says which and when), or when the Vicon log does not match the PLC log
(§4.2: the run cannot be scored as a lab would, so it counts as a failure, never as a success; its
numbers are computed at the best offset found and left out of every mean).
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import write_json_atomic, write_text_atomic

if TYPE_CHECKING:
    from cdprl.dataset import Dataset

__all__ = [
    "CONTROLLERS",
    "END_WINDOW_S",
    "displacement_since_start",
    "estimates",
    "evaluate_testline",
    "fit_compensation",
    "testline_metrics",
]

CONTROLLERS = ("open_loop", "open_loop_tension", "calibrated", "drl")
TESTLINE_STREAM = 3  # SeedSequence tag of test-line runs, apart from the datasets' cdprl.collect.KINDS (0-2)
END_WINDOW_S = 0.5  # end-point error: mean over the last 0.5 s of the hold (Vicon noise 0.1 mm)
AXES = ("x", "y", "z")


def displacement_since_start(p_ref: np.ndarray, episode_ids: np.ndarray) -> np.ndarray:
    """d (N, 3) [m]: the reference p_ref minus its value at the first transition of the row's episode
    (episodes are contiguous blocks of ``episode_ids``)."""
    first = np.r_[0, np.flatnonzero(np.diff(episode_ids)) + 1]
    start = np.repeat(p_ref[first], np.diff(np.r_[first, episode_ids.shape[0]]), axis=0)
    return p_ref - start


def fit_compensation(dataset: str | os.PathLike | Dataset) -> np.ndarray:
    """m* (3,): per axis, the least-squares fit of the uncompensated error e0 = (p - p_ref) - act_cum
    (Vicon, from the dataset's infos) by -m* d, with d the reference displacement since the episode's
    first transition; eq. (15)'s act_cum = m d then cancels it. ``dataset``: a file or a read Dataset."""
    from cdprl.dataset import Dataset, read_dataset

    ds = dataset if isinstance(dataset, Dataset) else read_dataset(dataset)
    inf = ds.infos
    d = displacement_since_start(inf["p_ref"], ds.episode_ids)
    e0 = inf["p"] - inf["p_ref"] - inf["act_cum"]
    return -(e0 * d).sum(axis=0) / np.maximum((d * d).sum(axis=0), 1e-12)


def experiment_dataset(path: str | os.PathLike) -> Dataset:
    """The dataset at ``path``, refused unless it records kind experiment (m* is a fit to the lab's
    Vicon errors; a simulation dataset's is another robot's)."""
    from cdprl.dataset import dataset_kinds, read_dataset

    ds = read_dataset(path)
    kinds = dataset_kinds(ds.attrs.get("config"))
    if kinds != {"experiment"}:
        got = ", ".join(sorted(kinds)) or "none recorded"
        raise CdprlError(
            f"{path}: controller 'calibrated' needs an experiment dataset (cdprl lab dataset), "
            f"this one is of kind {got}"
        )
    return ds


def _policy_factory(
    controller: str, policy_dir: str | None, dataset: str | None, bound: float, n_cables: int
):
    if controller == "drl":
        if policy_dir is None:
            raise CdprlError("lab evaluate: controller 'drl' needs --policy DIR")
        from cdprl.evaluate import check_policy
        from cdprl.policy import load_policy

        pol = load_policy(policy_dir, act_dim=3)  # x, y, z compensation
        check_policy(pol, "experiment", n_cables, "the lab twin's test line (cdprl lab evaluate)")
        return lambda o: lambda obs: pol.act(obs.astype(np.float32)).astype(np.float64) * bound
    if controller == "calibrated":
        if dataset is None:
            raise CdprlError("lab evaluate: controller 'calibrated' needs --dataset FILE.h5")
        m = fit_compensation(experiment_dataset(dataset))
        return lambda o: lambda obs: np.zeros(3) if o.homing else m * o.dx_ref
    zero = np.zeros(3)
    return lambda o: lambda obs: zero


def estimates(
    robot, enc_m: np.ndarray, tension_n: np.ndarray, stiffness_n: float
) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of the encoder lengths (N, m), plain and elastic-corrected (Fig. 11).

    Elastic: l = l_enc + (f l_enc - f_0 l_enc,0) / EA, the stretch relative to the first sample (the
    encoders are homed with the robot loaded at rest), EA the nominal stiffness [N].
    """
    from cdprl.kinematics import forward_kinematics

    fk = forward_kinematics(robot, enc_m, robot.home)
    stretched = enc_m + (tension_n * enc_m - tension_n[:1] * enc_m[:1]) / stiffness_n
    fk_el = forward_kinematics(robot, stretched, robot.home)
    return fk[:, :3], fk_el[:, :3]


def testline_metrics(
    t: np.ndarray, err: np.ndarray, move: tuple[float, float], prefix: str = ""
) -> dict[str, float]:
    """End-point error per axis (mean of the last END_WINDOW_S before ``move[1]`` + hold) and RMS on the move.

    ``err`` (N, 3) m; ``move`` = (start, end of hold) PLC times. Results in mm.
    """
    t0, t1 = move
    end = (t > t1 - END_WINDOW_S) & (t <= t1)
    on = (t >= t0) & (t <= t1)
    if not end.any() or not on.any():
        raise CdprlError("lab evaluate: the series does not cover the test line's move and hold")
    e_end = err[end].mean(axis=0) * 1e3
    out = {f"{prefix}end_{a}_mm": float(abs(e_end[i])) for i, a in enumerate(AXES)}
    out[f"{prefix}end_mm"] = float(np.linalg.norm(e_end))
    out[f"{prefix}rms_mm"] = float(np.sqrt(np.mean(np.sum(err[on] ** 2, axis=1))) * 1e3)
    out[f"{prefix}max_mm"] = float(np.max(np.linalg.norm(err[on], axis=1)) * 1e3)
    for i, a in enumerate(AXES):
        out[f"{prefix}rms_{a}_mm"] = float(np.sqrt(np.mean(err[on, i] ** 2)) * 1e3)
    return out


def evaluate_testline(
    cfg: dict[str, Any],
    controller: str,
    policy_dir: str | None,
    label: str,
    seed: int,
    out_dir: str | os.PathLike,
    dataset: str | None = None,
    payload_rel: float | None = None,
) -> dict[str, Any]:
    """Run the test line under ``controller``; write recordings, ``series.csv`` and ``metrics.json``.

    ``payload_rel`` replaces the lab robot's ``reality.payload.rel`` in the plant (the PLC and the
    controllers keep the nominal model)."""
    from cdprl.lab.build import match_config, read_matched, vicon_at
    from cdprl.lab.record import LabContext, write_recording
    from cdprl.lab.recordings import write_episode_index
    from cdprl.rollout import Guards, guard_violation

    if controller not in CONTROLLERS:
        raise CdprlError(f"lab evaluate: unknown controller '{controller}' (choose from {list(CONTROLLERS)})")
    ctx = LabContext.from_config(cfg, payload_rel=payload_rel)
    base = "open_loop_tension" if controller == "open_loop_tension" else "open_loop"
    factory = _policy_factory(controller, policy_dir, dataset, ctx.bound, ctx.robot.n_cables)
    seq = np.random.SeedSequence([int(cfg["collect"]["seed"]), TESTLINE_STREAM, int(seed)])
    with ctx.connect() as (plc, link):
        rec = ctx.run(plc, link, "test_line", base, factory, seq)
    out = Path(out_dir)
    write_recording(out, "test_line", rec, episode=900_000 + int(seed))
    write_episode_index(out, [("test_line", "test_line", int(seed))])
    plc_log, mocap, res = read_matched(out / "test_line", match_config(cfg))  # scored as a lab would
    t = plc_log.t_s
    vicon = vicon_at(mocap, res, t)  # a failed match still has its best offset: scored, never a success
    hit = guard_violation(ctx.robot, t, vicon, plc_log.tension_n, Guards())
    if not res.ok:
        hit = (0, f"timeline match failed: {res.reason}")
    tl = cfg["trajectories"]["experiment"]["test_line"]
    rest = ctx.timing.rest_s
    move = (rest, rest + float(tl["duration_s"]) + float(tl["hold_s"]))
    sel = (t >= move[0] - 0.2) & (t <= move[1]) & ~np.isnan(vicon).any(axis=1)
    t, vicon = t[sel], vicon[sel]
    ref, true = plc_log.ref_pos_m[sel], rec.true_pose[sel, :3]
    comp = plc_log.comp_cum_m[sel] if plc_log.comp_cum_m is not None else np.zeros_like(ref)
    fk, fk_el = estimates(
        ctx.robot, plc_log.enc_len_m[sel], plc_log.tension_n[sel], ctx.robot.cable["stiffness"]
    )
    series = {
        "t_s": t[:, None],
        "ref": ref,
        "vicon": vicon,
        "true": true,
        "comp": comp,
        "fk": fk,
        "fk_elastic": fk_el,
        "drl": ref + comp,
    }
    _write_series(out / "series.csv", series)
    metrics = {
        "label": label,
        "controller": controller,
        "seed": int(seed),
        "match_offset_ms": res.offset_s * 1e3,
        "match_cost_mm": res.cost_mm,
        # a guard on the load cells and the matched Vicon log (the rollout's guards); a stopped policy
        # loop (link, policy failure, non-finite action or observation) raises in
        # cdprl.lab.session.run_episode and leaves no metrics
        "terminated": hit is not None,
        "reason": "" if hit is None else hit[1],
    }
    metrics.update(testline_metrics(t, vicon - ref, move))
    metrics.update(testline_metrics(t, true - ref, move, prefix="true_"))
    on = (t >= move[0]) & (t <= move[1])
    for name, key in (("fk", "fk"), ("fk_elastic", "fk_elastic"), ("drl", "drl"), ("command", "ref")):
        rms = (
            np.sqrt(np.mean((series[key][on] - vicon[on]) ** 2, axis=0)) * 1e3
        )  # estimate vs Vicon (Fig. 11)
        metrics.update({f"est_{name}_rms_{a}_mm": float(rms[i]) for i, a in enumerate(AXES)})
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


def _write_series(path: Path, series: dict[str, np.ndarray]) -> None:
    names, cols = [], []
    for k, v in series.items():
        if k == "t_s":
            names.append("t_s")
        else:
            names += [f"{k}_{a}_m" for a in AXES]
        cols.append(v)
    data = np.hstack(cols)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in data:
        w.writerow([repr(float(v)) for v in row])
    write_text_atomic(path, buf.getvalue())
