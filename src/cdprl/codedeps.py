"""The source files a workflow rule runs: the import closure of its entry points, read from the package.

Each rule calls one ``cdprl`` sub-command; its code is the closure of the modules that command imports.
The closure is computed statically (``ast``) over ``src/cdprl``: every ``import cdprl...`` and
``from cdprl... import name`` anywhere in a module, at the top or inside a function (the commands
import lazily), plus the packages (``__init__.py``) on the way to each module, and ``name`` itself when
it is a submodule. An entry is a module (``cdprl.figures.fig9_returns``) or ``module:f1,f2``, which
takes the module's top-level imports and the imports inside those functions only (a command module
with several sub-commands, e.g. ``cdprl.commands.lab:_record,_config``). Modules reached through ``importlib``
with a computed name are not seen, so a rule that dispatches that way names the target module as a
second entry. The compiled module ``cdprl.drives`` is represented by its source ``drives.pyx``.

Used by ``workflow/rules/common.smk`` (``code(...)``): editing a figure module reruns that figure only,
editing the plant reruns collection onwards, not the figures of other stages.
"""

from __future__ import annotations

import ast
from pathlib import Path

from cdprl.errors import CdprlError

__all__ = ["closure", "module_file"]

PACKAGE = "cdprl"


def module_file(src: Path, name: str) -> Path | None:
    """The file of module ``name`` under ``src`` (``src/cdprl/...``), or None if it is not a module."""
    parts = name.split(".")
    base = src.joinpath(*parts)
    for p in (base.with_suffix(".py"), base / "__init__.py", base.with_suffix(".pyx")):
        if p.is_file():
            return p
    return None


def _imports_of(nodes: list[ast.AST], module: str, is_pkg: bool) -> set[str]:
    """cdprl modules imported by the statements ``nodes`` (walked recursively) of ``module``."""
    out: set[str] = set()
    pkg = module if is_pkg else module.rpartition(".")[0]
    for top in nodes:
        for node in ast.walk(top):
            if isinstance(node, ast.Import):
                out.update(a.name for a in node.names if a.name.split(".")[0] == PACKAGE)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.rsplit(".", node.level - 1)[0] if node.level > 1 else pkg
                    name = f"{base}.{node.module}" if node.module else base
                else:
                    name = node.module or ""
                if name.split(".")[0] != PACKAGE:
                    continue
                out.add(name)
                out.update(f"{name}.{a.name}" for a in node.names)  # kept only if a submodule
    return out


_TREES: dict[tuple[Path, int], ast.Module] = {}  # (file, mtime): the workflow asks once per rule


def _parse(path: Path) -> ast.Module:
    key = (path, path.stat().st_mtime_ns)
    if key not in _TREES:
        try:
            _TREES[key] = ast.parse(path.read_text(), filename=str(path))
        except SyntaxError as exc:
            raise CdprlError(f"{path}: cannot parse ({exc.msg}, line {exc.lineno})") from None
    return _TREES[key]


def _direct(src: Path, entry: str) -> tuple[Path, set[str]]:
    """(file, imported module names) of one entry ``module`` or ``module:function``."""
    name, _, func = entry.partition(":")
    path = module_file(src, name)
    if path is None:
        raise CdprlError(f"code dependencies: '{name}' is not a module under {src}")
    if path.suffix == ".pyx":
        return path, set()
    tree = _parse(path)
    is_pkg = path.name == "__init__.py"
    if not func:
        return path, _imports_of([tree], name, is_pkg)
    body = [n for n in tree.body if not isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)]
    fns = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    missing = [f for f in func.split(",") if f not in fns]
    if missing:
        raise CdprlError(f"code dependencies: {path} has no function '{missing[0]}'")
    return path, _imports_of(body + [fns[f] for f in func.split(",")], name, is_pkg)


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def closure(src: str | Path, entries: list[str]) -> list[str]:
    """Sorted source files (paths as given by ``src``) that the entries import, transitively."""
    src = Path(src)
    files: set[Path] = set()
    todo: list[str] = []
    for e in entries:
        path, names = _direct(src, e)
        files.add(path)
        todo += [*names, *_parents(e.partition(":")[0])]
    seen: set[str] = set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        path = module_file(src, name)
        if path is None:  # an imported name that is not a module (a function, a class)
            continue
        files.add(path)
        todo += _parents(name)
        if path.suffix != ".pyx":
            todo += sorted(_imports_of([_parse(path)], name, path.name == "__init__.py"))
    return sorted(str(p) for p in files)
