"""Deterministic matplotlib: one fixed style and a save helper giving byte-identical PNG and PDF files.

Importing this module selects the Agg backend and applies :data:`STYLE` over matplotlib's built-in defaults
(a user's matplotlibrc is ignored).  Settings that make output reproducible (docs/design.md
§4.5, verified with matplotlib 3.11.2): Agg; ``svg.hashsalt`` fixed, ``svg.fonttype = none``,
``pdf.fonttype = 42``; metadata without software version or date (PNG ``Software``; PDF ``CreationDate``,
``Creator``, ``Producer``; SVG ``Date``, ``Creator``); fixed figure size and dpi; DejaVu Sans (shipped
with matplotlib).  Draw nothing time- or host-dependent.

Use :func:`new_figure` (an Agg-backed :class:`~matplotlib.figure.Figure`, no pyplot global state) and
:func:`savefig`, which writes every format atomically (temporary name, then rename).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=True)

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cdprl.io import atomic_path

__all__ = ["COLORS", "DPI", "FIGSIZE", "STYLE", "apply_style", "new_figure", "savefig"]

FIGSIZE: tuple[float, float] = (7.0, 4.5)  # inches, the default figure size
DPI: int = 150  # PNG resolution (overridable per call; figure rules pass config figures.dpi)

# Paper colours: Fig. 7 training blue / validation red; Fig. 8 policies blue (circular), red (linear),
# green (combined).
COLORS: dict[str, str] = {
    "train": "#1f77b4",
    "val": "#d62728",
    "test": "#d62728",
    "linear": "#d62728",
    "circular": "#1f77b4",
    "combined": "#2ca02c",
    "open_loop": "#7f7f7f",
    "open_loop_tension": "#ff7f0e",
    "behaviour_max": "#8c564b",
    "drl": "#2ca02c",
    "fk": "#9467bd",
}

STYLE: dict[str, Any] = {
    "font.family": "sans-serif",
    "font.sans-serif": ["DejaVu Sans"],
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "legend.fontsize": 8.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.5,
    "figure.figsize": FIGSIZE,
    "figure.dpi": DPI,
    "savefig.dpi": DPI,
    "savefig.bbox": None,  # "tight" depends on text extents; keep the fixed canvas
    "svg.hashsalt": "cdprl",
    "svg.fonttype": "none",
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "pdf.compression": 6,
    "path.simplify": True,
    "axes.unicode_minus": False,
}

_METADATA: dict[str, dict[str, Any]] = {
    "png": {"Software": None},
    "pdf": {"CreationDate": None, "Creator": None, "Producer": None},
    "svg": {"Date": None, "Creator": None},
}


def apply_style() -> None:
    """Reset rcParams to matplotlib's built-in defaults and apply :data:`STYLE` (called at import)."""
    matplotlib.rcdefaults()
    matplotlib.rcParams.update(STYLE)


apply_style()


def new_figure(figsize: tuple[float, float] = FIGSIZE, dpi: int = DPI, **kwargs: Any) -> Figure:
    """A new Agg-backed figure of fixed size (inches) and dpi, independent of pyplot's figure manager."""
    apply_style()
    fig = Figure(figsize=figsize, dpi=dpi, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def savefig(
    fig: Figure,
    path_without_ext: str | os.PathLike,
    formats: Iterable[str] = ("png", "pdf"),
    dpi: int | None = None,
) -> list[Path]:
    """Write ``fig`` as ``<path>.png`` and ``<path>.pdf`` (or ``formats``), atomically and reproducibly.

    Two calls with the same figure content give identical bytes. Returns the paths written.
    """
    base = Path(path_without_ext)
    written = []
    for fmt in formats:
        if fmt not in _METADATA:
            raise ValueError(f"unsupported figure format {fmt!r} (use {', '.join(_METADATA)})")
        out = base.with_name(base.name + "." + fmt)
        with atomic_path(out) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi or fig.dpi, metadata=dict(_METADATA[fmt]))
        written.append(out)
    return written
