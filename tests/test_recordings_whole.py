"""Recordings that prove they are whole (reliability issue, items 3-5).

Each test breaks one episode of a real emulated recording the way a lab file breaks (an export cut at a
row boundary, a host log cut short or stopped, a duplicated or swapped row) and asserts that the episode is
a failed row of the match report with its reason while the other episode builds.
"""

from __future__ import annotations

import csv
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from cdprl.config import load_config
from cdprl.lab.build import build_dataset
from cdprl.lab.recordings import LOOP_FILE, PLC_FILE, episode_dirs, read_loop_log, write_loop_log

pytestmark = pytest.mark.timeout(180)
PLANNED_CYCLES = 398  # ci exp_path_1: 4 + 3 + 5 s parts, 2 x 1 s dwell, 2 x 1 s rest = 16 s / 40 ms - 2


@pytest.fixture(scope="module")
def lab_cfg() -> dict:
    cfg = load_config("config/ci.yaml")
    cfg["collect"]["experiment"]["repeats"] = 1
    return cfg


@pytest.fixture(scope="module")
def recorded(lab_cfg, tmp_path_factory) -> Path:
    """Two emulated behaviour episodes (ci: exp_path_1 and exp_path_2, one repeat each)."""
    from cdprl.lab.record import record_shard

    root = tmp_path_factory.mktemp("lab") / "rec"
    record_shard(lab_cfg, root, 0, 1, progress=False)
    return root


def _copy(recorded: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A copy of the recording and its exp_path_1 episode folder."""
    bad = tmp_path / "rec"
    shutil.copytree(recorded, bad)
    first = bad / episode_dirs(bad)[0][0]
    assert first.name.startswith("exp_path_1")
    return bad, first


def _build(cfg: dict, root: Path, tmp_path: Path) -> tuple[dict, dict[str, dict[str, str]]]:
    report = tmp_path / "report.csv"
    summary = build_dataset(cfg, [root], tmp_path / "ds.h5", report)
    rows = {r["episode"]: r for r in csv.DictReader(report.read_text().splitlines())}
    return summary, rows


def _failed(cfg: dict, root: Path, folder: Path, tmp_path: Path, pattern: str) -> str:
    """Build ``root``: ``folder`` is a failed row, its one-line reason matches ``pattern``; the rest build."""
    summary, rows = _build(cfg, root, tmp_path)
    row = rows[folder.name]
    assert row["ok"] == "0", f"{folder.name} built as a good episode"
    assert re.search(pattern, row["reason"]), row["reason"]
    assert "\n" not in row["reason"] and "Traceback" not in row["reason"]
    assert summary["episodes"] == 2 and summary["matched"] == 1
    return row["reason"]


def _edit_rows(path: Path, edit: Callable[[list[str]], list[str]], footer: str | None = None) -> None:
    """Apply ``edit`` to the data rows of a policy-loop log; the status line (if any) states the new row
    count, or is replaced by ``footer`` (``{n}``: the row count)."""
    lines = path.read_text().splitlines()
    head = lines[:2]  # the comment line and the header
    rows = [ln for ln in lines[2:] if not ln.startswith("#")]
    end = [ln for ln in lines[2:] if ln.startswith("#")]
    rows = edit(rows)
    if footer is None:
        end = [re.sub(r"rows \d+$", f"rows {len(rows)}", ln) for ln in end]
    else:
        end = [footer.format(n=len(rows))]
    path.write_text("\n".join([*head, *rows, *end]) + "\n")


# ---- 3. coverage of the planned duration and cycle count ---------------------------------------------------
def test_a_scope_export_cut_at_a_row_boundary_is_a_failed_row(lab_cfg, recorded, tmp_path):
    """Was: np.interp held p_ref at the last sample (up to 1000 mm off) and the episode built as good."""
    bad, first = _copy(recorded, tmp_path)
    scope = first / PLC_FILE
    lines = scope.read_bytes().split(b"\r\n")
    data0 = next(i for i, ln in enumerate(lines) if ln[:1].isdigit())
    keep = data0 + int(0.6 * (len(lines) - data0))
    scope.write_bytes(b"\r\n".join(lines[:keep]) + b"\r\n")  # a whole-row cut: still a valid export
    reason = _failed(lab_cfg, bad, first, tmp_path, r"plc_scope\.csv: covers \d+\.\d+ s")
    assert "of the planned 16 s of exp_path_1" in reason


def test_a_loop_log_short_of_its_planned_cycles_is_a_failed_row(lab_cfg, recorded, tmp_path):
    """A log that says it is complete but holds 150 of the 398 planned cycles is not the episode."""
    bad, first = _copy(recorded, tmp_path)
    _edit_rows(first / LOOP_FILE, lambda rows: rows[:150], footer="# end: complete; rows {n}")
    _failed(lab_cfg, bad, first, tmp_path, rf"policy_loop\.csv: 150 cycles, planned {PLANNED_CYCLES}")


def test_a_scope_export_with_a_missing_row_is_a_failed_row(lab_cfg, recorded, tmp_path):
    bad, first = _copy(recorded, tmp_path)
    scope = first / PLC_FILE
    lines = scope.read_bytes().split(b"\r\n")
    data0 = next(i for i, ln in enumerate(lines) if ln[:1].isdigit())
    del lines[data0 + 700]
    scope.write_bytes(b"\r\n".join(lines))
    gap = r"plc_scope\.csv: a gap of 20 ms after t = 7\.000 s \(sample time 10 ms\): rows missing"
    _failed(lab_cfg, bad, first, tmp_path, gap)


# ---- 4. an explicit status at the end of every loop log ------------------------------------------------
def test_the_recorder_ends_each_loop_log_with_its_status_and_row_count(recorded):
    for folder, _, _ in episode_dirs(recorded):
        text = (recorded / folder / LOOP_FILE).read_text()
        n = sum(1 for ln in text.splitlines()[2:] if not ln.startswith("#"))
        assert text.endswith(f"\n# end: complete; rows {n}\n")
        log = read_loop_log(recorded / folder / LOOP_FILE)
        assert log.status == "complete" and len(log) == n
    assert n == PLANNED_CYCLES


def test_a_loop_log_cut_to_150_lines_is_a_failed_row(lab_cfg, recorded, tmp_path):
    bad, first = _copy(recorded, tmp_path)
    log = first / LOOP_FILE
    log.write_text("\n".join(log.read_text().splitlines()[:150]) + "\n")
    _failed(lab_cfg, bad, first, tmp_path, r"policy_loop\.csv: no end-of-log status line .*cut short")


def _stopped_live_log(tmp_path: Path):
    """A real live loop over the emulated PLC whose policy returns NaN at cycle 5 (a safe stop)."""
    from test_hw_ads import FirstOrderPlant, plant_observation

    from cdprl.hardware.ads_link import AdsPlcLink
    from cdprl.hardware.emulated_plc import EmulatedPlc
    from cdprl.hardware.live import LiveLoop
    from cdprl.hardware.lockstep import LockstepClock
    from cdprl.hardware.safety import SafetyGuard

    calls = []

    def policy(obs: np.ndarray) -> np.ndarray:
        calls.append(1)
        return np.array([np.nan, 0.0, 0.0]) if len(calls) == 6 else np.zeros(3)

    plc = EmulatedPlc(FirstOrderPlant(), realtime=False).start()
    try:
        clock = LockstepClock(plc)
        with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as link:
            loop = LiveLoop(
                link, policy, SafetyGuard(), clock=clock, policy_time_s=5e-4, observation=plant_observation()
            )
            return loop.run(20)
    finally:
        plc.stop()


def test_a_stopped_live_loop_writes_its_status(tmp_path):
    log = _stopped_live_log(tmp_path)
    assert log.stopped and len(log.records) == 5
    path = tmp_path / LOOP_FILE
    write_loop_log(path, log, [False] * len(log.records))
    last = path.read_text().splitlines()[-1]
    assert last == "# end: stopped: cycle 5: the policy returned a non-finite action (nan, 0, 0); rows 5"
    back = read_loop_log(path)
    assert back.status == "stopped: cycle 5: the policy returned a non-finite action (nan, 0, 0)"
    assert len(back) == 5 and back.cols["k"].tolist() == [0, 1, 2, 3, 4]


def test_a_stopped_recording_is_a_failed_row(lab_cfg, recorded, tmp_path):
    bad, first = _copy(recorded, tmp_path)
    _edit_rows(
        first / LOOP_FILE, lambda rows: rows[:200], footer="# end: stopped: cycle 200: link lost; rows {n}"
    )
    _failed(lab_cfg, bad, first, tmp_path, r"policy_loop\.csv: the policy loop stopped: cycle 200: link lost")


@pytest.mark.parametrize(
    "footer, message",
    [
        ("# end: complete; rows 17", r"status line says 17 rows, the log has 398"),
        ("# end: finished", r"line 401: bad status line '# end: finished'"),
        ("# end: complete; rows {n}\n1,2,3", r"rows after the end-of-log status line"),
    ],
)
def test_a_wrong_status_line_is_a_failed_row(lab_cfg, recorded, tmp_path, footer, message):
    bad, first = _copy(recorded, tmp_path)
    _edit_rows(first / LOOP_FILE, lambda rows: rows, footer=footer)
    _failed(lab_cfg, bad, first, tmp_path, r"policy_loop\.csv: .*" + message)


# ---- 5. k, seq and plc_cycle increase as the contract says ---------------------------------------------
def _set(rows: list[str], i: int, col: int, value: str) -> list[str]:
    cells = rows[i].split(",")
    cells[col] = value
    return [*rows[:i], ",".join(cells), *rows[i + 1 :]]


CORRUPT = {
    "duplicated row": (lambda r: [*r[:100], r[99], *r[100:]], r"line 103: k 99 after 99: k must count 0,"),
    "swapped rows": (lambda r: [*r[:100], r[101], r[100], *r[102:]], r"line 103: k 101 after 99"),
    "seq skips": (lambda r: _set(r, 50, 1, str(int(r[50].split(",")[1]) + 1)), r"line 53: seq \d+ after \d+"),
    "plc_cycle back": (lambda r: _set(r, 50, 2, "10"), r"line 53: plc_cycle 10 after \d+"),
}


@pytest.mark.parametrize("kind", list(CORRUPT))
def test_a_corrupted_loop_log_is_a_failed_row(lab_cfg, recorded, tmp_path, kind):
    edit, message = CORRUPT[kind]
    bad, first = _copy(recorded, tmp_path)
    _edit_rows(first / LOOP_FILE, edit)
    _failed(lab_cfg, bad, first, tmp_path, r"policy_loop\.csv: " + message)


def test_the_project_recordings_still_build(lab_cfg, recorded, tmp_path):
    summary, rows = _build(lab_cfg, recorded, tmp_path)
    assert summary["matched"] == summary["episodes"] == 2, summary["failed"]
    assert {r["transitions"] for r in rows.values()} == {"236", "247"}
