"""Simulation evaluation (paper §3.5, Fig. 8): controllers and learned policies on validation trajectories.

Each run = (trajectory, controller, policy or none, seed) on the plant; metrics in millimetres:
RMS and end-point error per axis and in norm, max error norm, mean |action| per axis.

Controllers: ``open_loop``, ``open_loop_tension``, ``drl`` (open loop + a learned policy) and
``behaviour_max``: open loop + the eq. 14 behaviour policy at the top of the trajectory kind's m range
without noise, the best compensation the simulation datasets contain (the ceiling of an in-sample
learner such as IQL on them).

A policy is scored only by the evaluator of its domain (:func:`check_policy`): ``cdprl evaluate`` and the
generalisation stage's simulation branch take simulation policies, ``cdprl lab evaluate`` and the lab
branch experiment policies, and the policy's ``architecture.obs_dim`` must be the evaluator's observation
(3 m + 6 values for m cables, docs/design.md §3.8); a mismatch is one line naming the sidecar.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.behaviour import SimBehaviour
from cdprl.collect import plant_class, plant_truth, sim_timing
from cdprl.control import Controller
from cdprl.errors import CdprlError
from cdprl.figures.datafile import fmt
from cdprl.io import write_text_atomic
from cdprl.robot import load_robot
from cdprl.rollout import Episode, rollout
from cdprl.trajectory import Trajectory, trajectory_sets

__all__ = [
    "CONTROLLERS",
    "DOMAINS",
    "ERROR_METRICS",
    "METRICS",
    "behaviour_max",
    "check_policy",
    "episode_metrics",
    "evaluate",
    "policy_domain",
    "write_rows",
]

CONTROLLERS = ("open_loop", "open_loop_tension", "behaviour_max", "drl")

METRICS = (
    "rms_x_mm",
    "rms_y_mm",
    "rms_z_mm",
    "rms_mm",
    "end_x_mm",
    "end_y_mm",
    "end_z_mm",
    "end_mm",
    "max_mm",
    "act_x_mm",
    "act_y_mm",
    "act_z_mm",
)


ERROR_METRICS = tuple(m for m in METRICS if not m.startswith("act_"))

# a policy's domain -> the dataset kinds (cdprl.collect.KINDS) it is trained on (cdprl.training's presets)
DOMAINS: dict[str, frozenset[str]] = {
    "sim": frozenset({"linear", "circular"}),
    "experiment": frozenset({"experiment"}),
}
_DOMAIN_TEXT = {"sim": "simulation", "experiment": "experiment"}


def _dataset_kinds(dataset: Any) -> frozenset[str]:
    """The kinds the dataset a sidecar names records, when the file there is that dataset (its recorded
    content hash equals the sidecar's); empty otherwise (moved, replaced or unreadable: nothing derived)."""
    from cdprl.dataset import dataset_kinds

    if not isinstance(dataset, dict) or not dataset.get("path") or not dataset.get("content_hash"):
        return frozenset()
    path = Path(str(dataset["path"]))
    if not path.is_file():
        return frozenset()
    import h5py

    try:
        with h5py.File(path, "r") as f:
            digest, config = f.attrs.get("content_hash"), f.attrs.get("config")
        digest = digest.decode() if isinstance(digest, bytes) else str(digest)
        if digest != dataset["content_hash"]:
            return frozenset()
        return frozenset(dataset_kinds(json.loads(config)))
    except (OSError, TypeError, ValueError):
        return frozenset()


def policy_domain(meta: dict[str, Any]) -> tuple[str | None, str]:
    """(domain, what it is derived from) of a policy sidecar ``meta``: ``config.preset`` "sim" or
    "experiment", else the recorded kind of its training dataset (:func:`_dataset_kinds`); (None, "") when
    neither tells."""
    preset = (meta.get("config") or {}).get("preset")
    if preset in DOMAINS:
        return preset, f"config.preset '{preset}'"
    kinds = _dataset_kinds(meta.get("dataset"))
    for dom, want in DOMAINS.items():
        if kinds and kinds <= want:
            return dom, f"dataset kind {', '.join(sorted(kinds))}"
    return None, ""


def check_policy(policy: Any, domain: str, n_cables: int, evaluator: str) -> None:
    """Refuse, with one :class:`CdprlError` line naming the sidecar, a loaded ``policy`` of another domain
    than ``domain`` ("sim" | "experiment") or whose ``obs_dim`` is not the evaluator's observation
    (3 ``n_cables`` + 6 values). ``evaluator``: the command named in the message."""
    side = Path(policy.source).with_name("policy.json")
    dom, why = policy_domain(policy.meta)
    if dom is not None and dom != domain:
        article = "an" if dom == "experiment" else "a"
        raise CdprlError(
            f"{side}: {article} {_DOMAIN_TEXT[dom]} policy ({why}); {evaluator} scores "
            f"{_DOMAIN_TEXT[domain]} policies only"
        )
    want = 3 * int(n_cables) + 6
    if policy.obs_dim != want:
        raise CdprlError(
            f"{side}: architecture.obs_dim {policy.obs_dim}, but {evaluator}'s observation has {want} "
            f"values (3 x {n_cables} cables + 6, docs/design.md §3.8)"
        )


def episode_metrics(ep: Episode) -> dict[str, float]:
    """Tracking-error metrics of one episode [mm] (errors p - p_ref at every action cycle).

    A terminated episode (a guard tripped or the solver failed) is a failure, not a shorter episode: its
    error metrics (``rms_*``, ``end_*``, ``max_mm``) are NaN, never the values of the part it ran;
    ``act_*`` stay the mean |action| over the cycles it decided.
    """
    e = 1e3 * (ep.p - ep.p_ref)
    n = np.linalg.norm(e, axis=1)
    act = 1e3 * np.abs(ep.actions_m).mean(axis=0) if ep.actions_m.size else np.zeros(3)
    rms = np.sqrt((e**2).mean(axis=0))
    vals = [*rms, np.sqrt((n**2).mean()), *np.abs(e[-1]), n[-1], n.max(), *act]
    out = dict(zip(METRICS, (float(v) for v in vals), strict=True))
    if ep.terminated:
        out.update(dict.fromkeys(ERROR_METRICS, float("nan")))
    return out


def behaviour_max(cfg: dict[str, Any], kind: str):
    """Eq. 14 without noise at m = the top of ``collect.<kind>.m_range`` [s^2] (act = m a_ref [m]), as a
    rollout policy: the collection's :class:`SimBehaviour` with a one-point m range and eta = 0."""
    m = float(cfg["collect"][kind]["m_range"][1])
    b = SimBehaviour((m, m), eta=0.0)
    b.reset(np.random.default_rng(0))  # nothing random is drawn: m is fixed, eta is 0
    return lambda obs, info: b(info["acc_ref"], info["dx_ref"], info["homing"])


def evaluate(
    cfg: dict[str, Any],
    controller: str,
    policy_dir: str | None,
    label: str,
    seed: int,
    kinds: tuple[str, ...] = ("linear", "circular"),
    trajectories: dict[str, Trajectory] | None = None,
    payload_rel: float | None = None,
) -> tuple[list[dict], dict[str, np.ndarray]]:
    """Run ``controller`` (+ the policy in ``policy_dir`` for ``drl``) on every validation trajectory.

    ``trajectories``: run these instead (name -> trajectory of kind linear or circular, on the simulation
    robot, each episode as long as its trajectory; the generalisation stage's held-out set).
    ``payload_rel``: the plant's true payload relative to the nominal mass (replaces the robot's
    ``reality.payload.rel``; the controllers keep the nominal model).
    Returns metric rows and time series (per trajectory: t, p - p_ref, actions) for the figures. A row
    records ``terminated`` (bool) and its ``reason``; a terminated episode's error metrics and return are
    NaN (:func:`episode_metrics`). A non-finite observation or action of the policy raises
    :class:`cdprl.errors.NonFiniteError` (nothing is returned, so no metrics file is written).
    """
    robot = load_robot(cfg["robot"])
    truth = plant_truth(cfg, robot, payload_rel)
    sets = trajectory_sets(cfg, robot) if trajectories is None else trajectories
    bound = float(cfg["mdp"]["action_bound_m"])
    mode = cfg["evaluate"].get("plant_mode") or cfg["plant"]["mode"]
    plant_cls = plant_class({"plant": {**cfg["plant"], "mode": mode}})
    if controller not in CONTROLLERS:
        raise CdprlError(f"evaluate: unknown controller '{controller}' (choose from {list(CONTROLLERS)})")
    # compensated controllers (drl, behaviour_max) run on the open-loop base controller (eq. 16-17)
    base = Controller(robot, controller if controller.startswith("open_loop") else "open_loop")
    policy_fn = None
    if controller == "drl":
        if policy_dir is None:
            raise CdprlError("evaluate: controller 'drl' needs --policy DIR")
        from cdprl.policy import load_policy

        pol = load_policy(policy_dir, act_dim=3)  # x, y, z compensation (eq. 16-17)
        check_policy(pol, "sim", robot.n_cables, "the simulation evaluation (cdprl evaluate)")
        policy_fn = lambda obs, info: pol.act(obs[None].astype(np.float32))[0] * bound  # noqa: E731
    rows, series = [], {}
    for kind in kinds:
        if controller == "behaviour_max":
            policy_fn = behaviour_max(cfg, kind)
        if trajectories is None:
            names = sorted(n for n, t in sets.items() if t.kind == kind and t.set in cfg["evaluate"]["sets"])
            timing = sim_timing(cfg, kind)
        else:
            names = [n for n, t in sets.items() if t.kind == kind]
            timing = dataclasses.replace(sim_timing(cfg, kind), steps=None)
        for name in names:
            rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7, len(rows)]))
            ep = rollout(
                robot,
                truth,
                sets[name],
                base,
                policy_fn,
                timing,
                rng,
                bound,
                float(cfg["mdp"]["reward_action_weight"]),
                plant_cls=plant_cls,
            )
            row = {
                "label": label,
                "controller": controller,
                "seed": int(seed),
                "kind": kind,
                "trajectory": name,
                "terminated": bool(ep.terminated),
                "reason": ep.reason,
                # a terminated episode's partial sum of the (negative) rewards would look better: NaN
                "return": float("nan") if ep.terminated else float(ep.rewards.sum()),
            }
            row.update(episode_metrics(ep))
            rows.append(row)
            series[f"{name}/t"] = ep.t
            series[f"{name}/err_m"] = ep.p - ep.p_ref
            series[f"{name}/act_m"] = np.vstack([ep.actions_m, np.zeros((1, 3))])
    return rows, series


def write_rows(rows: list[dict], path: str | Path) -> None:
    """Metric rows as CSV (%.6g; booleans such as ``terminated`` as 0/1), atomically."""
    if not rows:
        raise CdprlError(f"{path}: no evaluation rows to write")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: fmt(v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())
