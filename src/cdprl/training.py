"""IQL training loop: dataset → tensors, epochs of gradient steps, CSV log, checkpoints, resume, export.

Output directory::

    log.csv                        one row per epoch (losses, mean predicted Q1/Q2/V on a fixed batch: Fig. 9)
    checkpoint.json                last good checkpoint: epoch, step, tensor file + sha256, state layout
    checkpoints/epoch_NNNN.safetensors   weights, Adam moments, RNG states of that checkpoint
    policy.safetensors, policy.json      the final policy (cdprl.policy)
    critics.safetensors, critics.json    the final online Q1, Q2 and V (cdprl.critics)

Determinism: ``torch.set_num_threads(config.threads)`` and ``torch.use_deterministic_algorithms(True)`` during
training; the same seed, data and thread count give the same bits, and resuming from a checkpoint gives the
bits of the uninterrupted run. Scalars are accumulated as tensors and read once per epoch (no per-step sync).

Device (``config.device``, :func:`cdprl.iql.training_device`): the dataset table, the networks, the Adam
state and the accumulators live on it. The minibatch indices are drawn on the CPU from the seeded CPU
generator and copied to the device (non-blocking), so every device sees the same samples and a checkpoint's
RNG state is the same on all of them. Checkpoints, the policy and the critics are written from CPU copies:
a policy trained on CUDA loads on the CPU with the same tensors. On CUDA, cuBLAS gets its deterministic
workspace (``CUBLAS_WORKSPACE_CONFIG`` ``:4096:8``, unless set), and the bits repeat only on the same GPU,
driver and torch build (:mod:`cdprl.iql`); the malloc tuning is for CPU training only.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from safetensors.torch import load_file, save_file
from torch import Tensor
from tqdm import tqdm

from cdprl.critics import save_critics
from cdprl.dataset import Dataset, dataset_kinds, read_dataset
from cdprl.errors import CdprlError
from cdprl.features import ROBOT_FEATURES, arch_entries, derived_map, extend, feature_columns
from cdprl.io import atomic_path, sha256_file, write_json_atomic, write_text_atomic
from cdprl.iql import (
    IQL,
    ActorGain,
    Batch,
    IQLConfig,
    config_change,
    resolve_reward_transform,
    training_device,
)
from cdprl.policy import save_policy

if TYPE_CHECKING:
    from cdprl.robot import Robot

LOG_COLUMNS = (
    "epoch",
    "steps",
    "v_loss",
    "q_loss",
    "policy_loss",
    "v_mean",
    "adv_mean",
    "weight_mean",
    "eval_q1",
    "eval_q2",
    "eval_q_mean",
    "eval_v",
    "steps_per_s",
    "elapsed_s",
)
# timing, not compared bit for bit; elapsed_s [s] counts from this process's first epoch, so it restarts
# at a resume (cdprl.record.earlier_attempts_s reads the attempts of a resumed training from the drops)
TIMING_COLUMNS = ("steps_per_s", "elapsed_s")
_STEP_KEYS = ("v_loss", "q_loss", "v_mean", "adv_mean")
_POLICY_KEYS = ("policy_loss", "weight_mean")
# seeds of the independent random streams, derived from config.seed (network init uses config.seed itself)
_SAMPLE_STREAM, _EVAL_STREAM = 0x5A3D, 0xE7A1


def observation_normalisation(obs: Tensor, eps: float) -> tuple[Tensor, Tensor]:
    """(mean, std) of observations (N, d) as float32; std + eps, and 1 for a feature with std < eps.

    A feature (nearly) constant in the data is centred, not scaled: dividing it by eps would turn a 1e-3
    deviation at run time into a unit one (e.g. the z action of the in-plane circles, which fed back
    through the "action to be performed" state and drove policies to the bound).
    """
    obs = obs.double()
    std = obs.std(0)
    return obs.mean(0).float(), torch.where(std < eps, 1.0, std + eps).float()


def dataset_robot(ds: Dataset, features) -> Robot | None:
    """The nominal robot model of a dataset (``lab_robot`` for the experiment, else ``robot``), loaded only
    when a derived feature needs it (cdprl.features.ROBOT_FEATURES)."""
    if not set(features) & ROBOT_FEATURES:
        return None
    from cdprl.robot import load_robot

    cfg = ds.attrs.get("config", {})
    name = cfg.get("lab_robot") if cfg.get("kind") == "experiment" else cfg.get("robot")
    if not name:
        raise CdprlError(f"{ds.path}: obs_features {list(features)} need a robot; the dataset names none")
    return load_robot(name)


class Data:
    """The dataset as one float32 tensor table [obs | act | rew | mask | next_obs] for one-gather sampling,
    built on the CPU and kept on ``config.device`` (``obs_mean`` / ``obs_std`` stay on the CPU)."""

    def __init__(self, ds: Dataset, config: IQLConfig) -> None:
        self.device = training_device(config.device)
        self.derived = derived_map(ds.obs_dim, config.obs_features, dataset_robot(ds, config.obs_features))
        observations = extend(ds.observations, self.derived)  # [obs | derived features] (cdprl.features)
        next_observations = extend(ds.next_observations, self.derived)
        self.raw_obs_dim, self.act_dim, self.n = ds.obs_dim, ds.act_dim, ds.n
        self.obs_dim = observations.shape[1]
        self.source = {"path": str(ds.path), "content_hash": ds.content_hash, "n": ds.n}
        obs = torch.from_numpy(observations).double()
        if config.normalize_observations:
            self.obs_mean, self.obs_std = observation_normalisation(obs, config.obs_norm_eps)
        else:
            self.obs_mean, self.obs_std = torch.zeros(self.obs_dim), torch.ones(self.obs_dim)
        self.data_stage = ds.reward_transform
        self.reward_scale, self.reward_shift = resolve_reward_transform(config, self.data_stage)
        rew = torch.from_numpy(ds.rewards).double() * self.reward_scale + self.reward_shift
        mask = 1.0 - torch.from_numpy(ds.terminals).double()  # time-outs bootstrap: mask stays 1

        def norm(x: Any) -> Tensor:
            return (torch.from_numpy(x) - self.obs_mean) / self.obs_std

        self.table = torch.cat(
            [
                norm(observations),
                torch.from_numpy(ds.actions),
                rew[:, None].float(),
                mask[:, None].float(),
                norm(next_observations),
            ],
            dim=1,
        ).contiguous()
        if not torch.isfinite(self.table).all():
            raise CdprlError(f"{ds.path}: non-finite training rewards after the reward transform")
        self.table = self.table.to(self.device)

    def batch(self, idx: Tensor) -> Batch:
        """The rows ``idx`` (indices on any device; copied to the table's without a host sync)."""
        t = self.table.index_select(0, idx.to(self.device, non_blocking=True))
        o, a = self.obs_dim, self.act_dim
        return Batch(t[:, :o], t[:, o : o + a], t[:, o + a], t[:, o + a + 1], t[:, o + a + 2 :])


# ------------------------------------------------------------------------------------ checkpoint I/O


def _flatten(obj: Any, prefix: str, tensors: dict[str, Tensor]) -> Any:
    """Nested state → JSON skeleton; tensors moved to ``tensors`` under their path."""
    if isinstance(obj, Tensor):  # a CPU copy, whatever device the tensor is on
        tensors[prefix] = obj.detach().to("cpu").contiguous().clone()
        return {"__tensor__": prefix}
    if isinstance(obj, dict):
        return {"__items__": [[k, _flatten(v, f"{prefix}/{k}", tensors)] for k, v in obj.items()]}
    if isinstance(obj, list | tuple):
        items = [_flatten(v, f"{prefix}/{i}", tensors) for i, v in enumerate(obj)]
        return {"__tuple__": items} if isinstance(obj, tuple) else items
    if obj is None or isinstance(obj, bool | int | float | str):
        return obj
    raise TypeError(f"cannot checkpoint {type(obj).__name__} at {prefix}")


def _unflatten(obj: Any, tensors: dict[str, Tensor]) -> Any:
    if isinstance(obj, dict):
        if "__tensor__" in obj:
            return tensors[obj["__tensor__"]]
        if "__items__" in obj:
            return {k: _unflatten(v, tensors) for k, v in obj["__items__"]}
        if "__tuple__" in obj:
            return tuple(_unflatten(v, tensors) for v in obj["__tuple__"])
    if isinstance(obj, list):
        return [_unflatten(v, tensors) for v in obj]
    return obj


def save_checkpoint(out: Path, iql: IQL, gen: torch.Generator, epoch: int, meta: dict[str, Any]) -> Path:
    """Tensor file first, then checkpoint.json pointing at it (atomic each); older tensor files removed."""
    # the only random stream training consumes is ``gen`` (init uses its own seeded generator, see IQL)
    state = {"iql": iql.state_dict(), "rng": {"sample": gen.get_state()}}
    tensors: dict[str, Tensor] = {}
    skeleton = _flatten(state, "s", tensors)
    rel = f"checkpoints/epoch_{epoch:04d}.safetensors"
    with atomic_path(out / rel) as tmp:
        save_file(tensors, str(tmp))
    write_json_atomic(
        out / "checkpoint.json",
        {
            **meta,
            "epoch": epoch,
            "step": iql.step,
            "file": rel,
            "sha256": sha256_file(out / rel),
            "state": skeleton,
        },
    )
    for old in (out / "checkpoints").glob("epoch_*.safetensors"):
        if old.name != Path(rel).name:
            old.unlink()
    return out / rel


def read_checkpoint_meta(path: Path) -> dict[str, Any]:
    """checkpoint.json as a dict; unreadable, truncated or not an object: one-line CdprlError."""
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CdprlError(
            f"{path}: unreadable checkpoint (truncated or not JSON: {' '.join(str(exc).split())}); "
            "delete it and the checkpoints folder to train afresh"
        ) from None
    if not isinstance(meta, dict):
        raise CdprlError(f"{path}: unreadable checkpoint (a JSON object expected)")
    return meta


def load_checkpoint(
    out: Path, iql: IQL, gen: torch.Generator, meta: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Restore ``iql`` and ``gen`` from out/checkpoint.json (its metadata ``meta`` if already read);
    returns the checkpoint metadata."""
    path = out / "checkpoint.json"
    meta = read_checkpoint_meta(path) if meta is None else meta
    try:
        file = out / meta["file"]
        if sha256_file(file) != meta["sha256"]:
            raise CdprlError(f"{file}: sha256 does not match {path}")
        state = _unflatten(meta["state"], load_file(str(file)))
    except (OSError, KeyError, ValueError) as exc:
        raise CdprlError(f"{path}: unreadable checkpoint: {' '.join(str(exc).split())}") from None
    iql.load_state_dict(state["iql"])
    gen.set_state(state["rng"]["sample"])
    return meta


def read_log(path: Path, n_rows: int) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))[:n_rows]


def _write_log(path: Path, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def _fmt(x: float) -> str:
    return repr(float(x))  # shortest exact round-trip text: logs compare bit for bit


# ----------------------------------------------------------------------------------------- training


def tune_malloc(mmap_threshold: int = 64 << 20, trim_threshold: int = 256 << 20) -> bool:
    """Keep glibc from returning freed tensor memory to the OS between gradient steps (process-wide).

    Every step allocates and frees ~0.5–1 MB activation buffers; with glibc's defaults these come from fresh
    mmap pages, costing ~440 page faults (~1.2 ms CPU) per step here. Fixed thresholds keep them on the heap
    (the in-process equivalent of preloading jemalloc/tcmalloc). Returns False where mallopt is unavailable.
    """
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3  # <malloc.h>
        return bool(
            libc.mallopt(m_mmap_threshold, mmap_threshold) and libc.mallopt(m_trim_threshold, trim_threshold)
        )
    except (OSError, AttributeError):
        return False


def train(
    dataset_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: IQLConfig,
    progress: bool = True,
    resume: bool | str = False,
) -> dict[str, Any]:
    """Train IQL on a dataset file into ``out_dir``; returns a summary (last log row, paths).

    ``resume``: True continues from out_dir/checkpoint.json (same config except ``epochs``, same dataset;
    anything else is an error); ``"if_compatible"`` continues from it when it is this run's and otherwise
    removes it and starts afresh, saying why on stderr (the workflow's jobs: a job ended mid-training picks
    up at its last epoch, with the bits of an uninterrupted run). A non-finite loss stops training with
    CdprlError; the last good checkpoint stays in place. Adopting a recorded training instead:
    :func:`cdprl.adopt.train_or_adopt`.
    """
    ds = read_dataset(dataset_path)
    check_preset_kind(ds, config.preset)
    return fit(ds, out_dir, config, progress, resume)


def fit(
    ds: Dataset,
    out_dir: str | os.PathLike,
    config: IQLConfig,
    progress: bool = True,
    resume: bool | str = False,
) -> dict[str, Any]:
    """:func:`train` on a dataset already read."""
    config.validate()
    if resume not in (False, True, "if_compatible"):
        raise ValueError(f"resume: {resume!r} is not False, True or 'if_compatible'")
    out = Path(out_dir)
    ckpt = out / "checkpoint.json"
    if ckpt.exists() and not resume:
        raise CdprlError(f"{ckpt}: exists; resume it (--resume) or choose another output directory")
    if training_device(config.device).type == "cuda":
        deterministic_cublas()
    else:
        tune_malloc()
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True)
    try:
        return _train(ds, out, config, progress, resume if ckpt.exists() else False)
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(deterministic)


def replay(ds: Dataset, config: IQLConfig, epochs: int = 1) -> list[dict[str, str]]:
    """The log rows of the first ``epochs`` epochs of this training, trained afresh in a temporary folder
    (no epoch's numbers depend on the run's total ``epochs``): what :mod:`cdprl.adopt` compares a recorded
    training's first rows with, bit for bit."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="cdprl-replay-") as tmp:
        fit(ds, tmp, dataclasses.replace(config, epochs=epochs), progress=False)
        return read_log(Path(tmp) / "log.csv", epochs)


def deterministic_cublas() -> None:
    """Give cuBLAS the fixed workspace ``torch.use_deterministic_algorithms(True)`` requires on CUDA
    (``CUBLAS_WORKSPACE_CONFIG=:4096:8``; a value already set is kept, and torch refuses a wrong one)."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")


# the collection kinds (cdprl.collect.KINDS) each paper preset is for; another preset ("custom") takes any
PRESET_KINDS: dict[str, set[str]] = {"sim": {"linear", "circular"}, "experiment": {"experiment"}}


def check_preset_kind(ds: Dataset, preset: str) -> None:
    """Refuse a paper preset (``cdprl train --preset``, or the domain ``cdprl train-d3rlpy --preset``
    trains for) on a dataset of the other domain (its recorded ``config.kind``); a dataset that records
    no kind (synthetic) passes."""
    want = PRESET_KINDS.get(preset)
    kinds = dataset_kinds(ds.attrs.get("config"))
    if want is None or not kinds or kinds <= want:
        return
    other = [name for name, k in PRESET_KINDS.items() if kinds <= k]
    hint = f"; use --preset {other[0]}" if other else ""
    raise CdprlError(
        f"{ds.path}: a dataset of kind {', '.join(sorted(kinds))}, not for preset '{preset}' "
        f"(kinds {', '.join(sorted(want))}){hint}"
    )


def actor_gain(ds: Dataset, config: IQLConfig) -> ActorGain | None:
    """The gain head's input (IQLConfig.actor_gain): the feature's extended-observation columns and the
    dataset's action bound; None without a gain head."""
    if config.actor_gain is None:
        return None
    cols = feature_columns(ds.obs_dim, config.obs_features, config.actor_gain)
    if len(cols) != ds.act_dim:
        raise CdprlError(
            f"actor_gain '{config.actor_gain}': {len(cols)} columns, the actions have {ds.act_dim}"
        )
    return ActorGain(tuple(cols), float(ds.attrs["action_scale_m"]))


@dataclasses.dataclass
class Run:
    """One training's state in the loop: its data, learner, random streams, log rows and checkpoint."""

    ds: Dataset
    out: Path
    config: IQLConfig
    data: Data
    iql: IQL
    gen: torch.Generator  # the minibatch stream, the only one training consumes
    eval_batch: Batch  # the fixed (s, a) of the logged mean Q1, Q2, V
    meta: dict[str, Any]  # what every checkpoint records besides its epoch
    rows: list[dict[str, Any]]
    start: int  # the epoch resumed from (0: fresh)
    last_good: int | None
    trainer: str = "single"  # or "stacked" (cdprl.stacked): recorded with the checkpoints and the policy

    def sample(self) -> Batch:
        """The next minibatch of this training's stream."""
        return self.data.batch(torch.randint(self.data.n, (self.config.batch_size,), generator=self.gen))


def open_run(ds: Dataset, out: Path, config: IQLConfig, resume: bool | str) -> Run:
    """A training's :class:`Run`, resumed from ``out``'s checkpoint as ``resume`` says (see :func:`train`)."""
    data = Data(ds, config)
    iql = IQL(data.obs_dim, data.act_dim, config, data.obs_mean, data.obs_std, actor_gain(ds, config))
    gen = torch.Generator().manual_seed(config.seed * 65_537 + _SAMPLE_STREAM)
    eval_gen = torch.Generator().manual_seed(config.seed * 65_537 + _EVAL_STREAM)
    eval_batch = data.batch(torch.randint(data.n, (min(config.eval_batch_size, data.n),), generator=eval_gen))
    meta = {
        "config": config.to_dict(),
        "dataset": str(ds.path),
        "dataset_content_hash": ds.content_hash,
        "torch": torch.__version__,
    }
    run = Run(ds, out, config, data, iql, gen, eval_batch, meta, [], 0, None)
    if resume == "if_compatible":
        checked = _compatible_checkpoint(out, meta, config.epochs, ds.identity_hashes())
    else:
        checked = _resumable_checkpoint(out, meta, config.epochs, ds.identity_hashes()) if resume else None
    if checked is not None:
        prev, run.rows = checked
        run.start = run.last_good = load_checkpoint(out, iql, gen, prev)["epoch"]
    return run


def end_epoch(
    run: Run, epoch: int, sums: list[Tensor], n_pi: int, dt: float, t_run: float
) -> dict[str, float]:
    """Close epoch ``epoch`` (0-based) of ``run``: its log row from the summed step values ``sums`` (the
    step keys, then the policy keys over ``n_pi`` policy steps), the evaluation batch's mean Q1, Q2, V, the
    log and the checkpoint; a non-finite value stops the training with CdprlError. Returns the stats."""
    ev = run.iql.evaluate(run.eval_batch.obs, run.eval_batch.act)
    vals = torch.stack([*sums, ev["eval_q1"], ev["eval_q2"], ev["eval_v"]]).tolist()  # one sync
    s = run.config.steps_per_epoch
    stats = dict(zip(_STEP_KEYS, (v / s for v in vals[: len(_STEP_KEYS)]), strict=True))
    pi_vals = vals[len(_STEP_KEYS) : len(_STEP_KEYS) + len(_POLICY_KEYS)]
    stats.update(zip(_POLICY_KEYS, (v / max(n_pi, 1) for v in pi_vals), strict=True))
    stats.update(zip(("eval_q1", "eval_q2", "eval_v"), vals[-3:], strict=True))
    stats["eval_q_mean"] = 0.5 * (stats["eval_q1"] + stats["eval_q2"])
    bad = [k for k, v in stats.items() if not math.isfinite(v)]
    if bad:
        last = run.last_good
        kept = f"last good checkpoint: epoch {last}" if last else "no checkpoint was written"
        raise CdprlError(
            f"{run.out}: training diverged in epoch {epoch + 1}: non-finite {', '.join(bad)} "
            f"({bad[0]} = {stats[bad[0]]}); stopped, {kept}"
        )
    run.rows.append(
        {
            "epoch": epoch + 1,
            "steps": run.iql.step,
            **{k: _fmt(stats[k]) for k in LOG_COLUMNS if k in stats},
            "steps_per_s": f"{s / dt:.1f}",
            "elapsed_s": f"{time.perf_counter() - t_run:.1f}",
        }
    )
    _write_log(run.out / "log.csv", run.rows)
    save_checkpoint(run.out, run.iql, run.gen, epoch + 1, {**run.meta, "log": run.rows})  # see _resumed_log
    run.last_good = epoch + 1
    return stats


def finish(run: Run) -> dict[str, Any]:
    """Write the log and export the policy and critics of a run whose epochs are done; its summary."""
    _write_log(run.out / "log.csv", run.rows)  # also when the checkpoint was already at the last epoch
    _export(run.out, run.iql, run.data, run.ds, run.config, run.trainer)
    return summarise(run.out, run.config, run.iql.step, run.start, run.rows)


def _train(ds: Dataset, out: Path, config: IQLConfig, progress: bool, resume: bool | str) -> dict[str, Any]:
    run = open_run(ds, out, config, resume)
    iql, bar_total = run.iql, None
    t_run = time.perf_counter()
    for epoch in range(run.start, config.epochs):
        t0 = time.perf_counter()
        acc = [torch.zeros((), device=iql.device) for _ in _STEP_KEYS]
        acc_pi = [torch.zeros((), device=iql.device) for _ in _POLICY_KEYS]
        n_pi = 0
        bar = tqdm(
            total=config.steps_per_epoch,
            desc=f"epoch {epoch + 1}/{config.epochs}",
            unit="step",
            file=sys.stderr,
            disable=not progress,
            leave=False,
            mininterval=0.5,
        )
        if bar_total is not None:
            bar.set_postfix_str(f"total ETA {bar_total}")
        for _ in range(config.steps_per_epoch):
            res = iql.update(run.sample())
            torch._foreach_add_(acc, [res[k] for k in _STEP_KEYS])
            if "policy_loss" in res:
                torch._foreach_add_(acc_pi, [res[k] for k in _POLICY_KEYS])
                n_pi += 1
            bar.update(1)
        bar.close()
        dt = time.perf_counter() - t0
        stats = end_epoch(run, epoch, [*acc, *acc_pi], n_pi, dt, t_run)
        bar_total = time.strftime("%H:%M:%S", time.gmtime((config.epochs - epoch - 1) * dt))
        if progress:
            print(
                f"epoch {epoch + 1}/{config.epochs}: q_loss {stats['q_loss']:.4g} "
                f"v_loss {stats['v_loss']:.4g} Q {stats['eval_q_mean']:.4g} V {stats['eval_v']:.4g} "
                f"{config.steps_per_epoch / dt:.0f} steps/s ETA {bar_total}",
                file=sys.stderr,
            )
    return finish(run)


def summarise(
    out: Path, config: IQLConfig, steps: int, resumed: int, rows: list[dict[str, Any]]
) -> dict[str, Any]:
    """What :func:`train` returns: paths, sizes, epochs taken over from a checkpoint, the last log row."""
    last = {k: int(v) if k in ("epoch", "steps") else float(v) for k, v in (rows[-1] if rows else {}).items()}
    return {
        "out_dir": str(out),
        "epochs": config.epochs,
        "steps": steps,
        "resumed_epochs": resumed,
        "last": last,
    }


def _resumed_log(prev: dict[str, Any], out: Path) -> list[dict[str, Any]]:
    """The log rows of the checkpoint's epochs: kept in checkpoint.json (log.csv is a workflow output, which
    Snakemake deletes when a job is ended), else log.csv's first rows; a missing epoch is an error."""
    n = int(prev.get("epoch", 0))
    rows = prev["log"] if isinstance(prev.get("log"), list) else read_log(out / "log.csv", n)
    if len(rows) != n or any(int(r.get("epoch", -1)) != i + 1 for i, r in enumerate(rows)):
        raise CdprlError(
            f"{out}/checkpoint.json: at epoch {n}, but the log of {n - len(rows)} of its epochs is lost "
            "(log.csv removed); delete the checkpoint to train afresh"
        )
    return rows


def _resumable_checkpoint(
    out: Path, meta: dict[str, Any], epochs: int, data: set[str]
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """out/checkpoint.json's metadata and its epochs' log rows if this run (``meta``, ``epochs``) can
    resume it; else CdprlError."""
    prev = read_checkpoint_meta(out / "checkpoint.json")
    _check_resumable(prev, meta, out, data)
    rows = _resumed_log(prev, out)
    if int(prev.get("epoch", 0)) > epochs:
        raise CdprlError(f"{out}/checkpoint.json: already at epoch {prev.get('epoch')} > epochs = {epochs}")
    return prev, rows


def _compatible_checkpoint(
    out: Path, meta: dict[str, Any], epochs: int, data: set[str]
) -> tuple[dict[str, Any], list[dict[str, Any]]] | None:
    """As :func:`_resumable_checkpoint` if this run can resume the checkpoint; otherwise None, and the
    checkpoint is removed (with the tensor files and the log it belongs to) so the run starts afresh."""
    try:
        return _resumable_checkpoint(out, meta, epochs, data)
    except CdprlError as exc:
        print(f"cdprl train: {exc}; starting afresh", file=sys.stderr)
    (out / "checkpoint.json").unlink()
    shutil.rmtree(out / "checkpoints", ignore_errors=True)
    (out / "log.csv").unlink(missing_ok=True)
    return None


def _check_resumable(prev: dict[str, Any], meta: dict[str, Any], out: Path, data: set[str]) -> None:
    if prev.get("dataset_content_hash") not in data:  # Dataset.identity_hashes
        raise CdprlError(f"{out}/checkpoint.json: was trained on another dataset (content hash differs)")
    change = config_change(prev.get("config", {}), meta["config"], skip=("epochs", "device"))
    if change is not None:  # a checkpoint is device-independent (CPU tensors)
        name, a, b = change
        raise CdprlError(f"{out}/checkpoint.json: cannot resume with changed '{name}' ({a!r} -> {b!r})")


def _export(out: Path, iql: IQL, data: Data, ds: Dataset, config: IQLConfig, trainer: str = "single") -> None:
    arch = {
        "type": "gaussian_mlp_tanh_mean",
        "obs_dim": data.raw_obs_dim,
        **arch_entries(config.obs_features, data.derived),
        "input_columns": iql.actor_columns,
        "act_dim": data.act_dim,
        "hidden": list(config.hidden if config.actor_hidden is None else config.actor_hidden),
        "activation": "relu",
        "log_std_range": [config.log_std_min, config.log_std_max],
    }
    if iql.gain is not None:
        g = {"feature": config.actor_gain, "columns": list(iql.gain.columns), "max": config.actor_gain_max}
        arch["gain"] = g
    meta = {
        "architecture": arch,
        "action_scale_m": float(ds.attrs["action_scale_m"]),
        "obs_normalization": {"enabled": config.normalize_observations, "eps": config.obs_norm_eps},
        "config": config.to_dict(),
        "dataset": {"path": str(ds.path), "content_hash": ds.content_hash, "n": ds.n},
        "reward_transform": {
            "data_stage": {"scale": data.data_stage[0], "shift": data.data_stage[1]},
            "training": {"scale": data.reward_scale, "shift": data.reward_shift},
        },
        "training": {"epochs": config.epochs, "steps": iql.step, "trainer": trainer, "device": config.device},
        "code": {"torch": torch.__version__},
    }
    cols = torch.tensor(iql.actor_columns, dtype=torch.long)
    mean, std = iql.obs_mean.cpu(), iql.obs_std.cpu()
    save_policy(out, iql.actor.state_dict(), mean[cols], std[cols], meta)
    save_critics(out, iql, data, config)
