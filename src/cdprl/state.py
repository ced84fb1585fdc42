"""The §2.4 state's named parts, for any cable count: the one definition of the observation's layout.

The state of an m-cable robot has 3 m + 6 values (30 for eight cables):

=====================  ==================  =====================================================
part                   columns             value
=====================  ==================  =====================================================
``encoders_prev``      0 .. m-1            encoder lengths at t_{k-1} [m]
``encoders``           m .. 2m-1           encoder lengths at t_k [m]
``reference``          2m .. 2m+2          p_ref when the action decided now completes [m]
``tensions``           2m+3 .. 3m+2        measured cable tensions at t_k [N]
``action_to_perform``  3m+3 .. 3m+5        the action performed in this cycle / the action bound
=====================  ==================  =====================================================

A derived feature of :mod:`cdprl.features` follows these columns in the order ``obs_features`` lists it
(``enc_delta``: m columns, ``xyz_delta``: 3). A config's column list (``iql.*.actor_exclude_obs`` /
``critic_exclude_obs``) may name parts and features as well as give indices (:func:`columns`); the
learner gets the indices.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from cdprl.errors import CdprlError

__all__ = ["FEATURE_WIDTHS", "PARTS", "cables", "columns", "layout", "state_dim"]

PARTS: tuple[tuple[str, Callable[[int], int]], ...] = (
    ("encoders_prev", lambda m: m),
    ("encoders", lambda m: m),
    ("reference", lambda m: 3),
    ("tensions", lambda m: m),
    ("action_to_perform", lambda m: 3),
)
#: columns of each derived feature (cdprl.features) for m cables
FEATURE_WIDTHS: dict[str, Callable[[int], int]] = {"enc_delta": lambda m: m, "xyz_delta": lambda m: 3}


def state_dim(n_cables: int) -> int:
    """Values of the state of an ``n_cables``-cable robot: 3 m + 6."""
    return sum(width(n_cables) for _, width in PARTS)


def cables(obs_dim: int) -> int:
    """The cable count m of a 3 m + 6 state (CdprlError for another size)."""
    m, rem = divmod(obs_dim - 6, 3)
    if rem or m < 1:
        raise CdprlError(f"state: an observation of {obs_dim} values is not a 3 m + 6 state")
    return m


def layout(n_cables: int, obs_features: Iterable[str] = ()) -> dict[str, range]:
    """Every part's and derived feature's columns in the extended observation [state | features]."""
    out, start = {}, 0
    blocks = [*PARTS, *((n, _feature_width(n)) for n in obs_features)]
    for name, width in blocks:
        out[name] = range(start, start + width(n_cables))
        start += width(n_cables)
    return out


def _feature_width(name: str) -> Callable[[int], int]:
    if name not in FEATURE_WIDTHS:
        raise CdprlError(f"obs_features: unknown feature '{name}' (choose from {sorted(FEATURE_WIDTHS)})")
    return FEATURE_WIDTHS[name]


def columns(spec: Iterable[int | str], n_cables: int, obs_features: Iterable[str] = ()) -> tuple[int, ...]:
    """The column indices of ``spec``: indices as they are, names of parts and features as their columns
    (:func:`layout`); sorted, each once. An unknown name is a CdprlError listing the names."""
    names = layout(n_cables, obs_features)
    out: set[int] = set()
    for item in spec:
        if isinstance(item, bool) or not isinstance(item, int | str):
            raise CdprlError(f"state column {item!r}: an index or one of {list(names)}")
        if isinstance(item, int):
            out.add(item)
        elif item in names:
            out.update(names[item])
        else:
            raise CdprlError(f"state column '{item}': not a part or feature of the state ({list(names)})")
    return tuple(sorted(out))
