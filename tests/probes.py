"""The fault probes of the reliability review: each probe test's group and outcome, and README
"Reliability"'s table of their counts, generated from the collected tests.

``python tests/probes.py`` prints the table; ``--write`` puts it into README.md (``make probes``).
``tests/test_probes.py`` fails when a probe file holds a test not listed here, or the README table differs.
A "silent" or "traceback" probe (a fault passing unnoticed, or ending in a traceback or a crash) is a
strict xfail test: the table counts what the probes are today.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
FILES = ("tests/test_faults.py", "tests/test_full_disk.py")
BEGIN = "<!-- probes: generated from tests/probes.py by `make probes` -->"
END = "<!-- probes: end -->"

GROUPS = {
    "link": "live link limits (PLC state, values, lock)",
    "inputs": "strict inputs (duplicate keys, robot schema)",
    "lab": "lab build, one broken episode",
    "files": "files and other holes",
    "disk": "a real full disk (2 MB tmpfs)",
}
OUTCOMES = {"clear": "clear error", "recovered": "recovered", "silent": "silent", "traceback": "traceback"}
KNOWN_HOLES = ("silent", "traceback")  # probes of these outcomes must be strict xfail tests

# test function -> (group, outcome); each parametrized case is one probe
PROBES: dict[str, tuple[str, str]] = {
    "test_cumulative_bound_holds_on_the_plc_over_two_connections": ("link", "recovered"),
    "test_emulated_plc_enforces_the_step_and_cumulative_limits_itself": ("link", "recovered"),
    "test_a_bare_sequence_number_applies_nothing": ("link", "clear"),
    "test_link_clips_the_increment_and_refuses_non_finite_values": ("link", "clear"),
    "test_allow_list_is_fixed_not_derived_from_the_symbol_map": ("link", "clear"),
    "test_a_second_live_loop_on_the_same_plc_is_refused": ("link", "clear"),
    "test_lab_live_settings_reach_the_live_loop": ("link", "clear"),
    "test_robot_yaml_is_checked_against_its_schema": ("inputs", "clear"),
    "test_workflow_configfile_with_duplicate_keys_is_refused": ("inputs", "clear"),
    "test_study_registry_with_duplicate_keys_is_refused": ("inputs", "clear"),
    "test_one_broken_episode_is_a_report_row_and_the_rest_build": ("lab", "recovered"),
    "test_atomically_written_files_get_the_umask_mode": ("files", "recovered"),
    "test_weights_and_checkpoints_get_the_umask_mode": ("files", "recovered"),
    "test_shell_rules_quote_every_path": ("files", "recovered"),
    "test_an_outdir_that_is_a_file_is_one_config_line": ("files", "clear"),
    "test_sigterm_during_merge_removes_the_temporary_file": ("files", "recovered"),
    "test_a_rerun_removes_the_temporary_file_of_a_killed_writer": ("files", "recovered"),
    "test_a_full_disk_during_merge_is_one_line": ("files", "clear"),
    "test_a_full_disk_during_training_is_one_line": ("files", "clear"),
    "test_a_full_disk_while_recording_the_lab_is_one_line": ("files", "clear"),
    "test_a_full_disk_while_saving_a_figure_leaves_no_half_file": ("files", "clear"),
    "test_a_full_disk_while_writing_a_record_is_one_line": ("files", "clear"),
    "test_a_full_disk_while_writing_the_config_reference_is_one_line": ("files", "clear"),
    "test_a_full_disk_while_taking_the_plc_lock_is_one_line": ("files", "clear"),
    "test_a_read_only_output_folder_is_refused_before_the_compute": ("files", "clear"),
    "test_the_dataset_kind_must_fit_the_preset_and_the_controller": ("files", "clear"),
    "test_action_scale_m_is_covered_by_the_content_hash": ("files", "clear"),
    "test_the_collection_kind_is_covered_by_the_content_hash": ("files", "clear"),
    "test_sidecar_act_dim_and_hidden_are_checked": ("files", "clear"),
    "test_a_truncated_checkpoint_is_one_line": ("files", "clear"),
    "test_non_finite_behaviour_settings_are_refused": ("files", "clear"),
    "test_iql_settings_are_refused": ("files", "clear"),
    "test_explicit_reward_settings_under_a_total_transform_are_refused": ("files", "clear"),
    "test_a_real_full_disk_is_one_line_and_leaves_nothing_half_written": ("disk", "clear"),
}
# tests in the probe files that check a mechanism rather than probe a fault: not counted
NOT_PROBES = {"test_what_hdf5_writes_after_the_failure_stays_readable_to_it"}

_COLLECT = """
import json, sys
import pytest

class Items:
    def pytest_collection_finish(self, session):
        self.items = [
            {"id": i.nodeid, "name": i.originalname, "xfail": [m.kwargs for m in i.iter_markers("xfail")]}
            for i in session.items
        ]

grab = Items()
rc = pytest.main(["--collect-only", "-q", "-p", "no:cacheprovider", *sys.argv[1:]], plugins=[grab])
sys.stdout.flush()
print("\\n" + json.dumps(getattr(grab, "items", None) if rc == 0 else None))
"""


class ProbeError(Exception):
    """A probe file's test without an entry in :data:`PROBES`, an entry without a test, or a known hole
    that is not a strict xfail."""


def collected() -> list[dict]:
    """The tests of :data:`FILES` as pytest collects them: node id, function name, xfail markers."""
    res = subprocess.run(
        [sys.executable, "-c", _COLLECT, *FILES],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    items = json.loads(res.stdout.strip().splitlines()[-1]) if res.stdout.strip() else None
    if res.returncode != 0 or items is None:
        raise ProbeError(f"collecting {', '.join(FILES)} failed:\n{res.stdout[-3000:]}{res.stderr[-3000:]}")
    return items


def counts(items: list[dict]) -> dict[str, Counter]:
    """Probes per group and outcome ("tried" too), checking every test against :data:`PROBES`."""
    names = {i["name"] for i in items}
    unknown = sorted(names - set(PROBES) - NOT_PROBES)
    stale = sorted((set(PROBES) | NOT_PROBES) - names)
    if unknown or stale:
        raise ProbeError(f"tests/probes.py: PROBES lacks {unknown} and lists tests that do not exist {stale}")
    table: dict[str, Counter] = {g: Counter() for g in GROUPS}
    for item in items:
        if item["name"] in NOT_PROBES:
            continue
        group, outcome = PROBES[item["name"]]
        if group not in GROUPS or outcome not in OUTCOMES:
            raise ProbeError(
                f"tests/probes.py: {item['name']}: unknown group {group!r} or outcome {outcome!r}"
            )
        hole, strict = outcome in KNOWN_HOLES, any(m.get("strict") for m in item["xfail"])
        if hole != strict or (not hole and item["xfail"]):
            want = "be a strict xfail test" if hole else "not be xfail"
            raise ProbeError(f"{item['id']}: a {outcome!r} probe must {want}")
        table[group].update(("tried", outcome))
    return table


def markdown(table: dict[str, Counter]) -> str:
    """The README table: one row per group and a total, between :data:`BEGIN` and :data:`END`."""
    total = sum(table.values(), Counter())
    head = ["probes", "tried", *OUTCOMES.values()]
    rows = [[GROUPS[g], *(str(c[k]) for k in ("tried", *OUTCOMES))] for g, c in table.items()]
    rows.append(["**total**", *(str(total[k]) for k in ("tried", *OUTCOMES))])
    width = [max(len(r[j]) for r in [head, *rows]) for j in range(len(head))]
    fit = [str.ljust] + [str.rjust] * (len(head) - 1)  # the group left, the counts right

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(f(c, w) for f, c, w in zip(fit, cells, width, strict=True)) + " |"

    cut = ["-" * (w + 2) if f is str.ljust else "-" * (w + 1) + ":" for f, w in zip(fit, width, strict=True)]
    return "\n".join([BEGIN, line(head), "|" + "|".join(cut) + "|", *map(line, rows), END])


def readme_table(text: str) -> str | None:
    """The generated block of README ``text``, or None when it has none."""
    if BEGIN not in text or END not in text:
        return None
    return text[text.index(BEGIN) : text.index(END) + len(END)]


def main(argv: list[str]) -> int:
    table = markdown(counts(collected()))
    if argv != ["--write"]:
        print(table)
        return 0
    text = README.read_text()
    old = readme_table(text)
    if old is None:
        print(f"{README}: no probes table (the lines {BEGIN!r} ... {END!r})", file=sys.stderr)
        return 1
    README.write_text(text.replace(old, table))
    print(f"{README}: probes table {'unchanged' if old == table else 'rewritten'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
