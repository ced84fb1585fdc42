"""The import closure of a rule's entry points (cdprl.codedeps) on a small package with known imports."""

from __future__ import annotations

from pathlib import Path

import pytest

from cdprl.codedeps import closure
from cdprl.errors import CdprlError


@pytest.fixture
def pkg(tmp_path: Path) -> Path:
    files = {
        "cdprl/__init__.py": "",
        "cdprl/a.py": "import numpy\nfrom cdprl.b import f\n\ndef g():\n    from cdprl import c\n",
        "cdprl/b.py": "def f():\n    import cdprl.sub.d\n",
        "cdprl/c.py": "",
        "cdprl/sub/__init__.py": "",
        "cdprl/sub/d.py": "from cdprl.drives import k\n",
        "cdprl/drives.pyx": "",
        "cdprl/cmd.py": (
            "from cdprl.c import X\n\ndef one():\n    from cdprl.a import g\n"
            "\ndef two():\n    import cdprl.b\n"
        ),
        "cdprl/unused.py": "",
    }
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return tmp_path


def _names(pkg: Path, entries: list[str]) -> list[str]:
    return [str(Path(p).relative_to(pkg)) for p in closure(pkg, entries)]


def test_function_level_imports_submodules_and_parents(pkg):
    assert _names(pkg, ["cdprl.a"]) == [
        "cdprl/__init__.py",
        "cdprl/a.py",
        "cdprl/b.py",
        "cdprl/c.py",
        "cdprl/drives.pyx",
        "cdprl/sub/__init__.py",
        "cdprl/sub/d.py",
    ]


def test_module_function_entry_takes_that_function_only(pkg):
    one = _names(pkg, ["cdprl.cmd:one"])
    two = _names(pkg, ["cdprl.cmd:two"])
    assert "cdprl/a.py" in one and "cdprl/a.py" not in two
    assert "cdprl/c.py" in two  # the module's top-level import counts for every function
    assert "cdprl/unused.py" not in one + two


@pytest.mark.parametrize(
    "entry, match",
    [("cdprl.nothere", "'cdprl.nothere' is not a module"), ("cdprl.cmd:three", "has no function 'three'")],
)
def test_bad_entry_one_line(pkg, entry, match):
    with pytest.raises(CdprlError, match=match):
        closure(pkg, [entry])


def test_syntax_error_names_the_file(pkg):
    (pkg / "cdprl" / "c.py").write_text("def (:\n")
    with pytest.raises(CdprlError, match=r"c\.py: cannot parse"):
        closure(pkg, ["cdprl.c"])
