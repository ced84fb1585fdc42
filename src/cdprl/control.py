"""Base controllers: commanded platform pose -> winch commands in encoder length (what the PLC sends).

All use the *nominal* robot model only.  The compensated (DRL) controller of eq. (16)-(17) is open loop
applied to the compensated pose p_a = p_r + act_cum + act_t^i, see :mod:`cdprl.rollout`.

* ``open_loop``: ideal inverse kinematics (eq. 1); the drives track the lengths with their encoders.
* ``open_loop_tension``: the "tension distribution form": the closed-form tension distribution (eq. 2-5) of
  the nominal model along the motion (dynamic wrench) gives each cable's tension f_i, and the command
  pre-compensates the elastic elongation with the nominal stiffness: the drive pays out the unstretched
  length l_i / (1 + f_i / EA) (encoders calibrated at home, so only differences from home matter).
"""

from __future__ import annotations

import numpy as np

from cdprl.errors import CdprlError
from cdprl.kinematics import cable_vectors, inverse_kinematics
from cdprl.robot import Robot
from cdprl.tension import closed_form, dynamic_wrench

__all__ = ["CONTROLLERS", "Controller", "OpenLoopPath"]

CONTROLLERS = ("open_loop", "open_loop_tension")


class Controller:
    """Maps poses (..., 6) [m, rad] (+ reference velocity/acceleration for the dynamic wrench) to encoder
    commands (..., m) [m]."""

    def __init__(self, robot: Robot, kind: str) -> None:
        if kind not in CONTROLLERS:
            raise CdprlError(f"controller '{kind}': unknown; choose one of {list(CONTROLLERS)}")
        self.robot, self.kind = robot, kind
        self.l_home = inverse_kinematics(robot, robot.home)
        if kind == "open_loop_tension":
            self.unstretched_home = self._unstretched(robot.home[None], np.zeros((1, 6)), np.zeros((1, 6)))[0]

    def _unstretched(self, poses: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> np.ndarray:
        r = self.robot
        lengths = inverse_kinematics(r, poses)
        wrench = dynamic_wrench(r, poses, vel, acc)
        forces, ok = closed_form(r, poses, wrench, r.f_min, r.f_max)
        if not np.all(ok):
            k = int(np.argmin(ok))
            raise CdprlError(
                f"open_loop_tension: closed form infeasible at pose {poses[k].round(4).tolist()}"
            )
        return lengths / (1.0 + forces / r.cable["stiffness"])

    def commands(
        self, poses: np.ndarray, vel: np.ndarray | None = None, acc: np.ndarray | None = None
    ) -> np.ndarray:
        """Encoder-length commands (N, m) for poses (N, 6) with reference velocity/acceleration (N, 6)."""
        poses = np.atleast_2d(np.asarray(poses, float))
        if self.kind == "open_loop":
            return inverse_kinematics(self.robot, poses)
        vel = np.zeros_like(poses) if vel is None else np.atleast_2d(vel)
        acc = np.zeros_like(poses) if acc is None else np.atleast_2d(acc)
        return self.l_home + (self._unstretched(poses, vel, acc) - self.unstretched_home)


class OpenLoopPath:
    """Open-loop commands (eq. 1) along sampled reference poses (N, 6), each shifted by a position
    compensation (eq. 16-17: p_a = p_r + act): l_i = |a_i - (P + act) - R b_i| = |v_i - act|.

    The cable vectors v of the reference are computed once (batched), so a command costs one small norm:
    the rollout asks for one per plant chunk.
    """

    def __init__(self, robot: Robot, poses: np.ndarray) -> None:
        self.vectors, _ = cable_vectors(robot, np.asarray(poses, float))  # (N, m, 3) m
        self.lengths = np.sqrt(np.sum(self.vectors**2, axis=-1))  # (N, m) m

    def commands(self, j: int, comp: np.ndarray) -> np.ndarray:
        """Encoder-length commands (m,) [m] at reference sample ``j`` with compensation ``comp`` (3,) [m]."""
        if not comp.any():
            return self.lengths[j]
        d = self.vectors[j] - comp
        return np.sqrt(np.sum(d * d, axis=1))

    def commands_batch(self, j: np.ndarray, comp: np.ndarray) -> np.ndarray:
        """:meth:`commands` for samples ``j`` (n,) with compensations ``comp`` (n, 3) [m]: (n, m) [m]."""
        d = self.vectors[j] - comp[:, None, :]
        return np.sqrt(np.sum(d * d, axis=-1))
