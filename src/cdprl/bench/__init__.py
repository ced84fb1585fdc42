"""Benchmarks: ``cdprl bench NAME --json``. Each module ``cdprl.bench.NAME`` has ``run() -> dict``.

Every figure is measured against a baseline measured in the same run (ratios, not absolute times alone).
Benchmarks measure; they are not tests and assert nothing.
"""

NAMES = ("kinematics", "plant", "collect", "iql", "stacked", "lab", "generalise", "reproduce")
