"""README.md and the docs pages name only what exists: relative links, repository paths, cdprl modules."""

from __future__ import annotations

import importlib
import itertools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = (
    "README.md",
    "docs/benchmarks.md",
    "docs/design.md",
    "docs/results.md",
    "docs/study.md",
    "docs/deviations.md",
    "docs/record.md",
    "docs/hardware.md",
    "docs/running.md",
)
# top-level entries of the repository a document may name (results/ is generated, never checked)
TRACKED = ("src/", "config/", "docs/", "tests/", "workflow/", "profiles/", "envs/", ".ci/")
FILES = ("Snakefile", "Makefile", "setup.py", "pyproject.toml")
LINK = re.compile(r"\]\(([^)\s]+)\)")
TICKS = re.compile(r"`([^`\n]+)`")
_ROOTS = "|".join(re.escape(t) for t in TRACKED)
PATH = re.compile(rf"(?<![\w./<-])((?:{_ROOTS})[\w.*{{}},/-]*)")
OUTPUT_FLAGS = ("--to ", "--out ")
MODULE = re.compile(r"^cdprl(?:\.\w+)+$")


def _expand(pattern: str) -> list[str]:
    """Brace expansion of one {a,b} group per position: config/{x,y}.yaml -> both paths."""
    m = re.search(r"\{([^{}]*)\}", pattern)
    if not m:
        return [pattern]
    heads = [pattern[: m.start()] + alt + pattern[m.end() :] for alt in m.group(1).split(",")]
    return list(itertools.chain.from_iterable(_expand(h) for h in heads))


def _exists(path: str) -> bool:
    path = path.rstrip(".,;:)")
    return all(any(ROOT.glob(p)) if "*" in p else (ROOT / p).exists() for p in _expand(path))


def _named_paths(text: str) -> set[str]:
    # an output argument names what a command will write, not what exists
    names = {m.group(1) for m in PATH.finditer(text) if not text[: m.start()].endswith(OUTPUT_FLAGS)}
    names |= {m.group(1) for m in TICKS.finditer(text) if m.group(1) in FILES}
    return {n for n in names if "<" not in n and not n.endswith("/NAME.yaml")}


def _module_ok(dotted: str) -> bool:
    """cdprl.a.b.C: the longest importable module prefix, the rest attributes of it."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("doc", DOCS)
def test_relative_links_exist(doc):
    text = (ROOT / doc).read_text()
    base = (ROOT / doc).parent
    missing = [
        t
        for t in LINK.findall(text)
        if not t.startswith(("http://", "https://", "#", "mailto:")) and not (base / t.split("#")[0]).exists()
    ]
    assert not missing, f"{doc}: links to missing files: {missing}"


@pytest.mark.parametrize("doc", DOCS)
def test_named_repository_paths_exist(doc):
    missing = sorted(p for p in _named_paths((ROOT / doc).read_text()) if not _exists(p))
    assert not missing, f"{doc}: names paths that do not exist: {missing}"


@pytest.mark.parametrize("doc", DOCS)
def test_named_cdprl_modules_exist(doc):
    text = (ROOT / doc).read_text()
    names = {t for t in TICKS.findall(text) if MODULE.match(t) and "NAME" not in t.split(".")}
    missing = sorted(n for n in names if not _module_ok(n))
    assert not missing, f"{doc}: names cdprl modules or attributes that do not exist: {missing}"


def _module_map() -> str:
    """docs/design.md's "Module map" section, up to the next section or the end."""
    text = (ROOT / "docs" / "design.md").read_text()
    start = text.index("\n## 8. Module map")
    end = text.find("\n## ", start + 1)
    return text[start:] if end < 0 else text[start:end]


def test_design_map_names_every_module():
    """docs/design.md's module map lists every module and sub-package of src/cdprl."""
    design = _module_map()
    pkg = ROOT / "src" / "cdprl"
    names = {p.name for p in pkg.glob("*.py") if p.name != "__init__.py"} | {"drives.pyx"}
    names |= {p.name + "/" for p in pkg.iterdir() if (p / "__init__.py").exists()}
    missing = sorted(n for n in names if n not in design)
    assert not missing, f"docs/design.md module map omits: {missing}"


def test_design_names_every_subcommand():
    """docs/design.md names every sub-command of `cdprl` (cdprl.cli.COMMANDS), as a whole word."""
    from cdprl.cli import COMMANDS

    text = (ROOT / "docs" / "design.md").read_text()
    missing = sorted(n for n in COMMANDS if not re.search(rf"(?<![\w-]){re.escape(n)}(?![\w-])", text))
    assert not missing, f"docs/design.md omits cdprl sub-commands: {missing}"


def test_path_finder_sees_paths_in_prose_and_commands():
    """Known answer for the extractor: paths in backticks, in commands and in prose; not results/."""
    text = (
        "see `config/quick.yaml` and tests/test_sim.py; `snakemake --configfile config/ci.yaml` results/x.csv"
    )
    assert _named_paths(text) == {"config/quick.yaml", "tests/test_sim.py", "config/ci.yaml"}
    assert _named_paths("`cdprl record --from results --to docs/results/new`") == set()
    assert _exists("tests/test_sim.py") and not _exists("tests/no_such_file.py")
    assert _exists("config/{quick,ci}.yaml") and not _exists("config/{quick,nope}.yaml")
    assert _module_ok("cdprl.robot.load_robot") and not _module_ok("cdprl.robot.no_such_name")
