"""The one way from the workflow config to the learner: the IQL settings of one training.

``iql.<preset>`` (the preset's overrides, IQLConfig field names) plus the shared sizes (``iql.epochs``,
``steps_per_epoch``, ``batch_size``, ``hidden``, ``torch_threads``), the seed and the device (only off the
default cpu), with the column lists resolved for the robot of the preset's domain (:mod:`cdprl.state`:
names of state parts and features become indices). The workflow's ``cdprl train --set`` arguments
(``workflow/rules/common.smk``), ``cdprl bench reproduce`` and the record's projection all come from here.
"""

from __future__ import annotations

from typing import Any

__all__ = ["COLUMN_KEYS", "LEARNER_KEYS", "iql_config", "resolve_columns", "training_settings"]

LEARNER_KEYS = ("learner", "d3rlpy")  # iql.experiment keys that choose the learner, not IQLConfig fields
COLUMN_KEYS = ("actor_exclude_obs", "critic_exclude_obs")


def _robot_cables(config: dict[str, Any], preset: str) -> int:
    from cdprl.robot import load_robot

    return load_robot(config["lab_robot"] if preset == "experiment" else config["robot"]).n_cables


def resolve_columns(section: dict[str, Any], n_cables: int) -> dict[str, Any]:
    """``section`` (an ``iql.<preset>`` mapping) with its column lists as sorted index lists."""
    from cdprl.state import columns

    feats = tuple(section.get("obs_features", ()))
    return {k: list(columns(v, n_cables, feats)) if k in COLUMN_KEYS else v for k, v in section.items()}


def training_settings(config: dict[str, Any], preset: str, seed: int) -> dict[str, Any]:
    """The IQLConfig overrides (field -> value; lists for tuples) of preset ``preset``'s training with
    ``seed`` under the workflow ``config`` (see the module docstring)."""
    iql = config["iql"]
    section = {k: v for k, v in iql[preset].items() if k not in LEARNER_KEYS}
    sets = resolve_columns(section, _robot_cables(config, preset))
    sets.update(
        epochs=iql["epochs"],
        steps_per_epoch=iql["steps_per_epoch"],
        batch_size=iql["batch_size"],
        hidden=list(iql["hidden"]),
        threads=iql["torch_threads"],
        seed=seed,
    )
    if iql.get("device", "cpu") != "cpu":
        sets["device"] = iql["device"]
    return sets


def iql_config(config: dict[str, Any], preset: str, seed: int = 0) -> Any:
    """The IQLConfig :func:`training_settings` describes."""
    from cdprl.iql import preset as iql_preset

    sets = training_settings(config, preset, seed)
    return iql_preset(preset, **{k: tuple(v) if isinstance(v, list) else v for k, v in sets.items()})
