"""Figures of the paper, each drawn from a data file (CSV/JSON) written beside it (DESIGN §4 "Figures").

Every module ``cdprl.figures.NAME`` exposes ``plot(data_path) -> Figure``; :func:`render` draws one and
saves PNG + PDF deterministically (:mod:`cdprl.plotting`).  Command line (used by the workflow rules)::

    python -m cdprl.figures NAME --data DATA --out PATH_WITHOUT_EXT [--dpi N] [--prov PROV.json]

The ``cdprl figures`` sub-command can dispatch here through :data:`FIGURES` and :func:`render`.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

__all__ = ["FIGURES", "render"]

# figure name -> module under cdprl.figures
FIGURES: dict[str, str] = {
    "fig2_robot": "cdprl.figures.fig2_robot",
    "fig7_trajectories": "cdprl.figures.fig7_trajectories",
}


def render(name: str, data: str | os.PathLike, out: str | os.PathLike, dpi: int | None = None) -> list[Path]:
    """Draw figure ``name`` from ``data`` and write ``out``.png and ``out``.pdf; return the paths."""
    from cdprl.plotting import savefig

    if name not in FIGURES:
        raise KeyError(f"unknown figure {name!r} (known: {', '.join(sorted(FIGURES))})")
    module = importlib.import_module(FIGURES[name])
    fig = module.plot(Path(data))
    return savefig(fig, out, dpi=dpi)
