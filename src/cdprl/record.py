"""The results record: a committed, self-describing copy of a finished (or partly finished) results tree.

``write_record(results, to)`` writes into ``to``:

* ``summary.md`` (the claims with their verdicts) copied from ``results/summary.md``; with
  ``partial=True`` and no ``results/summary.md`` (the run is being done stage by stage), a generated
  status page instead: which stages are complete, their wall times, and that no claim is decided yet;
* ``tables/``: every ``*.md`` and ``*.csv`` under ``results/tables`` (sub-folders kept);
* ``figures/``: every ``*.png`` under ``results/figures``, downscaled to at most ``MAX_WIDTH_PX`` wide;
* ``record.json``: the code's git commit and the config hashes read from the results' provenance sidecars
  (``*.prov.json``, :mod:`cdprl.provenance`), the machine, the wall time per stage summed from the
  Snakemake benchmark files (``results/benchmarks/STAGE/**/*.tsv``, column ``s``; a resumed training adds
  its earlier attempts from its log, :func:`earlier_attempts_s`) and which stages are
  complete: a stage is complete when every output file of its rules is done (status ``ok``, plan
  ``no update``) in ``snakemake --summary --config outdir=RESULTS`` for the given config, run in the
  workflow checkout that holds the results tree (:func:`workflow_root`: its rules and sources decide what is
  up to date, not those of the checkout the command runs from);
* ``outputs/``: the finished outputs' small text files (``*.csv``, ``*.json``, ``*.md`` of at most
  ``MAX_OUTPUT_BYTES``; not provenance sidecars), paths as under ``results/``, so a partial record holds
  each finished job's numbers (the evaluations' metrics, the lab match report); and each finished
  training's folder whole (weights, sidecar, log, provenance), so ``adopt_trainings: DIR/outputs`` lets a
  new checkout adopt them instead of training for hours (:mod:`cdprl.adopt`).

The command is the record's only writer: ``record.json`` lists every file written, and the files an
earlier record in ``to`` listed that this one does not write are removed.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import platform
import shutil
import subprocess
import sys
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cdprl.carry import PACKED, pack
from cdprl.errors import CdprlError
from cdprl.io import atomic_path, sha256_file, write_json_atomic, write_text_atomic

MAX_WIDTH_PX = 1200
MAX_OUTPUT_BYTES = 256 * 1024
MAX_POLICY_BYTES = 2 * 1024 * 1024  # a paper policy (2 x 256 ReLU actor) is about 0.3 MB
FORMAT = "cdprl-record-2"  # 2: sha256 of every file, carried checkpoints


def _stage(rule: str) -> str:
    from cdprl.bench.reproduce import STAGE_OF_RULE

    return STAGE_OF_RULE.get(rule, "figures")


def read_sidecars(results: Path) -> list[dict[str, Any]]:
    """Every ``*.prov.json`` under ``results`` (path relative to it under ``"path"``)."""
    out = []
    for p in sorted(results.rglob("*.prov.json")):
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CdprlError(f"{p}: unreadable provenance sidecar ({exc})") from None
        if not isinstance(rec, dict) or "rule" not in rec:
            raise CdprlError(f"{p}: not a provenance sidecar (no 'rule')")
        out.append({**rec, "path": str(p.relative_to(results))})
    return out


def provenance(results: Path, sidecars: list[dict[str, Any]], root: Path) -> dict[str, Any]:
    """git commit(s) and config hashes from the sidecars; when none records a commit, the HEAD (flagged)
    of ``root``, the workflow checkout that holds the results (:func:`workflow_root`)."""
    from cdprl.provenance import git_state

    commits: dict[str, list[str]] = {}
    dirty = False
    for s in sidecars:
        if s.get("git_commit"):
            commits.setdefault(s["git_commit"], []).append(s["path"])
            dirty |= bool(s.get("git_dirty"))
    if commits:
        tables = next((s for s in sidecars if s["path"] == "tables/tables.prov.json"), None)
        main = tables["git_commit"] if tables and tables.get("git_commit") else None
        if main is None:
            main = Counter({c: len(v) for c, v in commits.items()}).most_common(1)[0][0]
        src = "provenance sidecars" + (" (the tables rule's)" if tables else " (the most common)")
    else:
        main, dirty_head = git_state(root)
        if main is None:
            raise CdprlError(f"{results}: no sidecar records a git commit and {root} is not in git")
        src = f"HEAD of the workflow checkout {root} when the record was written: no sidecar records a commit"
        commits, dirty = {main: []}, bool(dirty_head)
    md5: dict[str, str] = {}
    for s in sidecars:
        if "config_md5" in s:
            md5[s["path"]] = s["config_md5"]
    return {
        "git_commit": main,
        "git_commit_source": src,
        "git_commits": {c: sorted(v) for c, v in commits.items()},
        "git_dirty": dirty,
        "config_md5": md5,
    }


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _mem_bytes() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def machine(sidecars: list[dict[str, Any]]) -> dict[str, Any]:
    """This host (CPU model, logical cores, memory) and the versions the results were produced with
    (python, torch, platform: from the sidecars when they record them, else this interpreter's)."""
    from cdprl.provenance import package_versions

    with_pk = [s for s in sidecars if s.get("packages")]
    if with_pk:
        last = with_pk[-1]
        py, pk, plat, src = last.get("python"), last["packages"], last.get("platform"), "provenance sidecars"
    else:
        py, pk, plat, src = platform.python_version(), package_versions(), platform.platform(), "this host"
    return {
        "cpu_model": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "memory_bytes": _mem_bytes(),
        "python": py,
        "torch": pk.get("torch"),
        "packages": pk,
        "platform": plat,
        "versions_source": src,
        "host_note": "CPU, cores and memory are those of the host that wrote the record",
    }


def earlier_attempts_s(log: Path) -> float:
    """Training time [s] of a resumed training's earlier attempts, from its log.csv: ``elapsed_s`` restarts
    at each resume (:mod:`cdprl.training`), so every segment but the last ends an attempt that the job's
    Snakemake benchmark (its last run only) does not count; 0 for a training run in one go. An attempt
    of one epoch that ran faster than the resumed first epoch shows no drop: at most that epoch is missed."""
    with log.open(newline="") as f:
        try:
            elapsed = [float(r["elapsed_s"]) for r in csv.DictReader(f)]
        except (KeyError, TypeError, ValueError):
            raise CdprlError(f"{log}: not a training log (no numeric elapsed_s column)") from None
    return sum(a for a, b in itertools.pairwise(elapsed) if b < a)


def adopted_training_s(log: Path) -> float | None:
    """The last attempt's time [s] of the training an adopted policy came from (its provenance's
    ``extra.adopted.wall_time_s``, else the log's last ``elapsed_s``), which the adopting job's benchmark
    (seconds of copying) does not count; None for a policy trained by its own job. Earlier attempts are
    in the copied log (:func:`earlier_attempts_s`)."""
    prov = log.parent / "policy.prov.json"
    adopted = json.loads(prov.read_text()).get("extra", {}).get("adopted") if prov.is_file() else None
    if not adopted:
        return None
    if "wall_time_s" in adopted:
        return float(adopted["wall_time_s"])
    with log.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1]["elapsed_s"]) if rows else 0.0


def stage_wall_times(results: Path, done: Sequence[str] = ()) -> dict[str, dict[str, float | int]]:
    """Per stage (the folder under ``results/benchmarks``): jobs, summed wall ``s`` and ``cpu_time``; the
    train stage adds the earlier attempts of its resumed trainings (the finished ones, ``done``: output
    paths under ``results``) as ``earlier_attempts_s``, and the trainings its adopted policies came from as
    ``adopted_training_s`` (:func:`adopted_training_s`), to its wall time."""
    out: dict[str, dict[str, float | int]] = {}
    root = results / "benchmarks"
    for p in sorted(root.rglob("*.tsv")) if root.is_dir() else []:
        stage = p.relative_to(root).parts[0] if len(p.relative_to(root).parts) > 1 else "other"
        with p.open(newline="") as f:
            rows = list(csv.DictReader(f, delimiter="\t"))
        if not rows or "s" not in rows[0]:
            raise CdprlError(f"{p}: not a Snakemake benchmark file (no 's' column or no row)")
        st = out.setdefault(stage, {"jobs": 0, "wall_s": 0.0, "cpu_time_s": 0.0})
        try:
            st["wall_s"] += float(rows[-1]["s"])
            cpu = rows[-1].get("cpu_time", "")
            st["cpu_time_s"] += float(cpu) if cpu not in ("", "NA", "-") else 0.0
        except ValueError:
            raise CdprlError(f"{p}: non-numeric wall time {rows[-1]['s']!r}") from None
        st["jobs"] += 1
    logs = [results / rel for rel in done if Path(rel).name == "log.csv" and "policies" in Path(rel).parts]
    extra = {p: earlier_attempts_s(p) for p in logs}
    adopted = [t for t in (adopted_training_s(p) for p in logs) if t is not None]
    if any(extra.values()) or adopted:
        st = out.setdefault("train", {"jobs": 0, "wall_s": 0.0, "cpu_time_s": 0.0})
    if any(extra.values()):
        st["earlier_attempts_s"] = sum(extra.values())
        st["resumed_jobs"] = sum(v > 0 for v in extra.values())
        st["wall_s"] += st["earlier_attempts_s"]
    if adopted:
        st["adopted_jobs"], st["adopted_training_s"] = len(adopted), sum(adopted)
        st["wall_s"] += st["adopted_training_s"]
    return {k: {**v, "wall_h": v["wall_s"] / 3600} for k, v in out.items()}


def workflow_root(results: Path) -> Path:
    """The checkout whose workflow produced ``results``: the nearest folder above it holding a
    ``Snakefile`` and ``workflow/``; this package's source tree when the results tree is in none."""
    from cdprl.bench.collect import _ci_config

    for p in (results, *results.parents):
        if (p / "Snakefile").is_file() and (p / "workflow").is_dir():
            return p
    return _ci_config().parents[1]


def stage_status(results: Path, root: Path, configfiles: list[str]) -> dict[str, Any]:
    """Per stage: the output files not up to date, by stage and rule, from ``snakemake --summary`` with
    ``outdir`` = ``results``. An output is done when its status is ``ok`` and its plan ``no update``:
    present, not outdated, and no output of its job missing (a running job's first file is not done)."""
    cmd = [sys.executable, "-m", "snakemake", "--summary", "--nolock", "--configfile", *configfiles]
    cmd += ["--config", f"outdir={results}"]
    res = subprocess.run(cmd, cwd=root, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["?"])[-1]
        raise CdprlError(f"{' '.join(configfiles)}: snakemake --summary failed: {tail}")
    rows = list(csv.DictReader(res.stdout.splitlines(), delimiter="\t"))
    if not rows or not {"status", "rule", "plan"} <= set(rows[0]):
        raise CdprlError("snakemake --summary: no rule/status/plan table in its output (format changed?)")
    missing: dict[str, list[str]] = {}
    done: dict[str, list[str]] = {}
    rules: dict[str, dict[str, int]] = {}
    for r in rows:
        st, ok = _stage(r["rule"]), r["status"] == "ok" and r["plan"] == "no update"
        path = os.path.relpath(r["output_file"], results)
        (done if ok else missing).setdefault(st, []).append(path)
        count = rules.setdefault(f"{st}/{r['rule']}", {"done": 0, "outputs": 0})
        count["done"] += ok
        count["outputs"] += 1
    return {
        "stages_complete": sorted(set(done) - set(missing)),
        "stages_missing": sorted(missing),
        "missing_outputs": {k: sorted(v) for k, v in sorted(missing.items())},
        "outputs_done_per_rule": dict(sorted(rules.items())),
        "_done_outputs": {k: sorted(v) for k, v in sorted(done.items())},
    }


def small_outputs(results: Path, status: dict[str, Any]) -> list[str]:
    """The finished outputs worth committing beside summary.md and tables/: text (csv, json, md) of at most
    ``MAX_OUTPUT_BYTES``, provenance sidecars excluded (their content is in record.json), and every output
    of the train stage (each finished training's policy folder whole, weights of at most
    ``MAX_POLICY_BYTES``), which a later run adopts instead of training again (``adopt_trainings``,
    :mod:`cdprl.adopt`)."""
    out = []
    for stage, rels in status["_done_outputs"].items():
        for rel in rels:
            if rel == "summary.md" or rel.startswith("tables/"):
                continue  # copied as the record's own summary.md and tables/
            p = results / rel
            if not p.is_file():
                continue
            if stage == "train":
                keep = p.stat().st_size <= MAX_POLICY_BYTES
            else:
                text = p.suffix in (".csv", ".json", ".md") and not p.name.endswith(".prov.json")
                keep = text and p.stat().st_size <= MAX_OUTPUT_BYTES
            if keep:
                out.append(rel)
    return sorted(out)


def finished_folders(status: dict[str, Any]) -> list[str]:
    """The training folders (relative to the results) whose policy is a done output of the train stage."""
    rels = status["_done_outputs"].get("train", [])
    return sorted(Path(p).parent.as_posix() for p in rels if Path(p).name == "policy.safetensors")


def read_earlier(to: Path) -> dict[str, Any]:
    """The record.json already in ``to`` ({} when there is none)."""
    old = to / "record.json"
    if not old.is_file():
        return {}
    try:
        rec = json.loads(old.read_text())
    except (OSError, json.JSONDecodeError):
        raise CdprlError(f"{old}: unreadable earlier record") from None
    if not isinstance(rec, dict):
        raise CdprlError(f"{old}: unreadable earlier record (not an object)")
    return rec


def _epoch(ckpt: Path) -> int:
    try:
        return int(json.loads(ckpt.read_text())["epoch"])
    except (OSError, KeyError, TypeError, ValueError):
        return -1


def kept_trainings(results: Path, to: Path, earlier: dict[str, Any], done: list[str]) -> dict[str, Any]:
    """The earlier record's trainings that this run has not caught up with, kept as they are: a finished
    one this run has not finished, a carried one this run holds no checkpoint of at least its epoch. So a
    record only ever gains trainings and epochs, whichever jobs a run reached before it was recorded.
    Each kept file must still have the sha256 the earlier record lists. Returns the kept folders
    (``finished``, ``carried`` with their epochs) and the kept files' hashes (``sha256``)."""
    old = earlier.get("trainings") or {}
    hashes, files = earlier.get("sha256") or {}, earlier.get("files", [])
    kept: dict[str, Any] = {"finished": [], "carried": {}, "sha256": {}}
    for folder in old.get("finished", []):
        if folder not in done:
            kept["finished"].append(folder)
            kept["sha256"].update({f: hashes.get(f) for f in files if f.startswith(f"outputs/{folder}/")})
    for folder, info in (old.get("carried") or {}).items():
        if folder not in done and _epoch(results / folder / "checkpoint.json") < int(info["epoch"]):
            kept["carried"][folder] = info
            kept["sha256"].update(
                {
                    f"outputs/{folder}/{n}": hashes.get(f"outputs/{folder}/{n}")
                    for n in ("checkpoint.json", PACKED)
                }
            )
    for rel, digest in kept["sha256"].items():
        if not (to / rel).is_file() or digest is None or sha256_file(to / rel) != digest:
            raise CdprlError(f"{to / rel}: missing or changed since the earlier record listed its sha256")
    return kept


def carry_trainings(
    results: Path, dest: Path, status: dict[str, Any], skip: set[str] = frozenset()
) -> dict[str, dict[str, int]]:
    """Pack the checkpoint of every training of this run (a train-stage output folder of the workflow) that
    has not finished (its policy is not a done output) into the same folder under ``dest``
    (:func:`cdprl.carry.pack`), but the folders ``skip``; a checkpoint in another run's tree under
    ``results`` (e.g. the design's ``results/designs/...``) is that run's record's.
    returns, by folder relative to ``results``, its epoch, epochs and packed size [bytes]. A running
    training is packed at its last finished epoch."""
    import torch

    done = set(finished_folders(status)) | set(skip)
    rels = [*status["_done_outputs"].get("train", []), *status["missing_outputs"].get("train", [])]
    folders = {Path(p).parent.as_posix() for p in rels if Path(p).name == "policy.safetensors"}
    out: dict[str, dict[str, int]] = {}
    for rel in sorted(folders - done):  # this run's trainings only (not another run's tree inside it)
        if not (results / rel / "checkpoint.json").is_file():
            continue
        meta = pack(results / rel, dest / rel, torch_version=torch.__version__)
        epochs = int(meta.get("config", {}).get("epochs", 0))
        out[rel] = {"epoch": int(meta["epoch"]), "epochs": epochs, "packed_bytes": meta["packed"]["bytes"]}
    return out


def status_page(
    status: dict[str, Any], walls: dict[str, dict[str, float | int]], carried: dict[str, dict[str, int]]
) -> str:
    """The summary of a partial record: no claim is decided until the tables stage has run."""
    lines = [
        "# Results record (partial)",
        "",
        "The run is being done stage by stage; `summary.md` with the claims' verdicts is written by the",
        "tables stage, which has not run yet. No claim is decided by this record.",
        "",
        "| stage | rule | outputs done | stage wall time [h] |",
        "|---|---|---|---|",
    ]
    for key, n in status["outputs_done_per_rule"].items():
        st, rule = key.split("/", 1)
        wall = float(walls.get(st, {}).get("wall_h", 0.0))
        lines.append(f"| {st} | {rule} | {n['done']} / {n['outputs']} | {wall:.2f} |")
    complete = ", ".join(status["stages_complete"]) or "none"
    lines += ["", f"Stages complete: {complete}. The finished outputs' small tables are under `outputs/`."]
    if carried:
        lines += ["", "Unfinished trainings carried in this record (a later run resumes them):", ""]
        lines += ["| training | epoch |", "|---|---|"]
        lines += [f"| {rel} | {c['epoch']} / {c['epochs']} |" for rel, c in carried.items()]
    return "\n".join(lines) + "\n"


def verify_record(to: str | os.PathLike) -> list[str]:
    """What is wrong with the record in ``to``: each file ``record.json`` lists that is missing or has
    another sha256 than it lists (a record interrupted while being written, or edited by hand); [] when
    the record is whole. record.json is written last, so an interrupted write shows here."""
    to = Path(to)
    rec = read_earlier(to)
    if not rec:
        return [f"{to}/record.json: not found"]
    hashes = rec.get("sha256")
    if not isinstance(hashes, dict):
        return [f"{to}/record.json: lists no sha256 of its files (format {rec.get('format')!r})"]
    problems = []
    for rel in rec.get("files", []):
        if not (to / rel).is_file():
            problems.append(f"{to / rel}: listed in record.json but missing")
        elif hashes.get(rel) != sha256_file(to / rel):
            problems.append(f"{to / rel}: sha256 differs from record.json's (changed after the record)")
    return problems


def _png_small(src: Path, dst: Path, max_width: int) -> tuple[int, int]:
    from PIL import Image

    with Image.open(src) as im:
        im.load()
        w, h = im.size
        if w > max_width:
            im = im.resize((max_width, max(1, round(h * max_width / w))), Image.Resampling.LANCZOS)
        with atomic_path(dst) as tmp:
            im.save(tmp, format="PNG", optimize=True)
        return im.size


def write_record(
    results: str | os.PathLike,
    to: str | os.PathLike,
    configfile: str | list[str] = "config/config.yaml",
    root: str | os.PathLike | None = None,
    max_width: int = MAX_WIDTH_PX,
    partial: bool = False,
) -> dict[str, Any]:
    """Write the record of ``results`` into ``to`` (see the module docstring); returns record.json.
    ``root``: the workflow checkout to judge the outputs in (default :func:`workflow_root`)."""
    results, to = Path(results).resolve(), Path(to)
    root = Path(root).resolve() if root is not None else workflow_root(results)
    summary = results / "summary.md"
    if not summary.is_file() and not partial:
        raise CdprlError(
            f"{summary}: not found (the tables stage has not finished; --partial records the finished stages)"
        )
    if to.resolve() == results or results in to.resolve().parents:
        raise CdprlError(f"--to {to}: must not be inside the results tree {results}")
    if not results.is_dir():
        raise CdprlError(f"--from {results}: not a folder")
    sidecars = read_sidecars(results)
    configfiles = [configfile] if isinstance(configfile, str) else list(configfile)
    status = stage_status(results, root, configfiles)
    walls = stage_wall_times(results, [p for v in status["_done_outputs"].values() for p in v])
    written: list[str] = []
    to.mkdir(parents=True, exist_ok=True)
    for rel in small_outputs(results, status):
        with atomic_path(to / "outputs" / rel) as tmp:
            shutil.copyfile(results / rel, tmp)
        written.append(f"outputs/{rel}")
    earlier = read_earlier(to)
    kept = kept_trainings(results, to, earlier, finished_folders(status))
    carried = carry_trainings(
        results, to / "outputs", status, skip=set(kept["finished"]) | set(kept["carried"])
    )
    written += [f"outputs/{rel}/{name}" for rel in carried for name in ("checkpoint.json", PACKED)]
    written += sorted(kept["sha256"])
    tables = results / "tables"
    for p in sorted(tables.rglob("*")) if tables.is_dir() else []:
        if p.is_file() and p.suffix in (".md", ".csv"):
            rel = Path("tables") / p.relative_to(tables)
            with atomic_path(to / rel) as tmp:
                shutil.copyfile(p, tmp)
            written.append(rel.as_posix())
    figures = results / "figures"
    sizes = {}
    for p in sorted(figures.rglob("*.png")) if figures.is_dir() else []:
        rel = Path("figures") / p.relative_to(figures)
        sizes[rel.as_posix()] = list(_png_small(p, to / rel, max_width))
        written.append(rel.as_posix())
    page = (
        summary.read_text()
        if summary.is_file()
        else status_page(status, walls, {**carried, **kept["carried"]})
    )
    write_text_atomic(to / "summary.md", page)
    written.append("summary.md")
    rec = {
        "format": FORMAT,
        "results_dir": str(results),
        "config": " ".join(configfiles),
        "workflow_root": str(root),
        **provenance(results, sidecars, root),
        "machine": machine(sidecars),
        "partial": not summary.is_file(),
        "wall_time_per_stage": walls,
        **{k: v for k, v in status.items() if not k.startswith("_")},
        "figure_sizes_px": sizes,
        "trainings": {
            "finished": sorted({*finished_folders(status), *kept["finished"]}),
            "carried": dict(sorted({**carried, **kept["carried"]}.items())),
            "kept_from_earlier_record": sorted({*kept["finished"], *kept["carried"]}),
        },
        "files": sorted(written),
        "sha256": {rel: kept["sha256"].get(rel) or sha256_file(to / rel) for rel in sorted(written)},
        "writer": "cdprl record --from RESULTS --to DIR (no hand edits)",
    }
    for rel in sorted(set(earlier.get("files", [])) - set(written)):  # an earlier record's, only those
        (to / rel).unlink(missing_ok=True)
    write_json_atomic(to / "record.json", rec)  # last: its hashes vouch for the files written before
    return rec
