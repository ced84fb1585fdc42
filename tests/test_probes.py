"""README "Reliability"'s table is the one generated from the probe tests (tests/probes.py)."""

from __future__ import annotations

import probes
import pytest


def test_the_readme_table_is_generated_from_the_probes():
    items = probes.collected()
    table = probes.counts(items)
    assert sum(c["tried"] for c in table.values()) == sum(i["name"] not in probes.NOT_PROBES for i in items)
    assert all(c["silent"] == 0 and c["traceback"] == 0 for c in table.values())
    assert probes.readme_table(probes.README.read_text()) == probes.markdown(table), (
        "README.md's probes table is stale: run `make probes`"
    )


def test_an_unlisted_test_or_an_unmarked_hole_is_refused(monkeypatch):
    items = [{"id": f"f.py::{n}", "name": n, "xfail": []} for n in [*probes.PROBES, *probes.NOT_PROBES]]
    with pytest.raises(probes.ProbeError, match=r"PROBES lacks \['test_new'\] and lists .* \[\]$"):
        probes.counts([*items, {"id": "f.py::test_new", "name": "test_new", "xfail": []}])
    name = next(iter(probes.PROBES))
    monkeypatch.setitem(probes.PROBES, name, ("link", "silent"))
    with pytest.raises(probes.ProbeError, match=rf"f\.py::{name}: a 'silent' probe must be a strict xfail"):
        probes.counts(items)
    items[0]["xfail"] = [{"strict": True, "reason": "a known hole"}]
    assert probes.counts(items)["link"]["silent"] == 1
    monkeypatch.setitem(probes.PROBES, name, ("link", "clear"))
    with pytest.raises(probes.ProbeError, match=r"a 'clear' probe must not be xfail"):
        probes.counts(items)
