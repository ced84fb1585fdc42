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
from cdprl.kinematics import inverse_kinematics
from cdprl.robot import Robot
from cdprl.tension import closed_form, dynamic_wrench

__all__ = ["CONTROLLERS", "Controller"]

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
