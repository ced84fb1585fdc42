"""Shared test settings."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _own_plc_lock_dir(tmp_path_factory, monkeypatch):
    """Each test takes the live loop's host PLC lock (cdprl.hardware.safety.PlcLock) in its own folder:
    emulated PLCs of two test processes on one machine can share a target name, and a lock in the shared
    default folder would refuse the other process's loop."""
    monkeypatch.setenv("CDPRL_LOCK_DIR", str(tmp_path_factory.mktemp("plc-locks")))
