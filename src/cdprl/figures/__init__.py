"""Figures of the paper, each drawn from a data file (CSV/JSON) written beside it (docs/design.md §4.5).

Every module ``cdprl.figures.NAME`` exposes ``plot(data_path) -> Figure``; :func:`render` draws one and
saves PNG + PDF deterministically (:mod:`cdprl.plotting`).  The one command line, used by the workflow
rules, is the ``cdprl figures`` sub-command (:mod:`cdprl.commands.figures`)::

    cdprl figures NAME [--inputs RESULT ...] --data DATA --out PATH_WITHOUT_EXT [--dpi N] [--prov PROV.json]

It dispatches here: :func:`build` writes a figure's data file from result files (Fig. 8, 9, ...),
:func:`render` draws it.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

__all__ = ["BUILD_OPTIONS", "FIGURES", "build", "render"]

# figure name -> module under cdprl.figures
FIGURES: dict[str, str] = {
    "fig2_robot": "cdprl.figures.fig2_robot",
    "fig7_trajectories": "cdprl.figures.fig7_trajectories",
    "fig8a_linear": "cdprl.figures.fig8_policies",
    "fig8b_circular": "cdprl.figures.fig8_policies",
    "fig9_returns": "cdprl.figures.fig9_returns",
    "ablations": "cdprl.figures.ablations",
    "fig10_testline": "cdprl.figures.fig10_testline",
    "fig11_estimation": "cdprl.figures.fig11_estimation",
    "fig4_6_timing": "cdprl.figures.fig_timing",
    "fig_design_ablations": "cdprl.figures.fig_design_ablations",
    "fig_generalisation": "cdprl.figures.fig_generalisation",
}
# figures whose data file is built from result files by ``module.build(inputs, data, **options)``
BUILD_OPTIONS: dict[str, dict[str, str]] = {
    "fig8a_linear": {"kind": "linear"},
    "fig8b_circular": {"kind": "circular"},
    "fig9_returns": {},
    "ablations": {},
    "fig10_testline": {},
    "fig11_estimation": {},
    "fig4_6_timing": {},
    "fig_generalisation": {},
}


def render(name: str, data: str | os.PathLike, out: str | os.PathLike, dpi: int | None = None) -> list[Path]:
    """Draw figure ``name`` from ``data`` and write ``out``.png and ``out``.pdf; return the paths."""
    from cdprl.plotting import savefig

    if name not in FIGURES:
        raise KeyError(f"unknown figure {name!r} (known: {', '.join(sorted(FIGURES))})")
    module = importlib.import_module(FIGURES[name])
    fig = module.plot(Path(data))
    return savefig(fig, out, dpi=dpi)


def build(name: str, inputs: list[str | os.PathLike], data: str | os.PathLike) -> Path:
    """Write the data file of figure ``name`` from result files ``inputs`` (see :data:`BUILD_OPTIONS`)."""
    if name not in BUILD_OPTIONS:
        raise KeyError(f"figure {name!r} has no data builder (its data comes from another stage)")
    module = importlib.import_module(FIGURES[name])
    module.build(inputs, data, **BUILD_OPTIONS[name])
    return Path(data)
