"""The project's Exudyn plant behind the emulated PLC task (:class:`cdprl.hardware.EmulatedPlc`).

:class:`ExudynStepper` implements :class:`cdprl.hardware.interfaces.PlantStepper`: every 2 ms PLC cycle the
PLC's motion program commands the compensated pose p_a = p_r(t) + comp (eq. 16-17), the base controller
(open loop or tension form, nominal model) turns it into winch commands, and the plant advances one cycle.
The plant is the one ``plant.mode`` names (:func:`cdprl.collect.plant_class`, passed by
:class:`cdprl.lab.record.LabContext`): elastic cables, or ANCF cables (:class:`cdprl.ancf.FlexiblePlant`,
stepped cycle by cycle as the elastic one; about 3.6 times its cost per PLC cycle, docs/design.md §5).
"""

from __future__ import annotations

import numpy as np

from cdprl.control import Controller, OpenLoopPath
from cdprl.errors import CdprlError
from cdprl.hardware.interfaces import PlantOutput
from cdprl.plant import ElasticPlant
from cdprl.reality import TrueModel
from cdprl.robot import Robot
from cdprl.trajectory import Trajectory, sample

__all__ = ["ExudynStepper"]


class ExudynStepper:
    """One PLC cycle of the Exudyn plant per :meth:`step` (the emulated lab's robot).

    Args:
        robot: nominal model (the PLC's kinematics); true: the plant's parameters (reality gap);
        traj: the reference the PLC's motion program runs (held at its end pose afterwards);
        controller: ``open_loop`` or ``open_loop_tension``; dt_s: PLC cycle [s]; seed: sensor-noise stream;
        plant_cls: the plant factory (``ElasticPlant``, or ``FlexiblePlant`` with its element count).
    """

    def __init__(
        self,
        robot: Robot,
        true: TrueModel,
        traj: Trajectory,
        controller: str = "open_loop",
        dt_s: float = 0.002,
        seed: int = 0,
        plant_cls=ElasticPlant,
    ) -> None:
        self.dt_s = float(dt_s)
        self.robot, self.controller = robot, Controller(robot, controller)
        self.ref = sample(traj, self.dt_s)
        self.path = OpenLoopPath(robot, self.ref.pos) if self.controller.kind == "open_loop" else None
        first = self._commands(0, np.zeros(3))
        self.plant = plant_cls(robot, true, self.dt_s, first, np.random.default_rng(seed))
        self.k = 0

    def _commands(self, k: int, comp_m: np.ndarray) -> np.ndarray:
        j = min(k, self.ref.t.shape[0] - 1)
        if self.path is not None:
            return self.path.commands(j, comp_m)
        if np.any(comp_m != 0.0):
            raise CdprlError("ExudynStepper: compensation needs the open-loop base controller")
        return self.controller.commands(self.ref.pos[j], self.ref.vel[j], self.ref.acc[j])[0]

    def step(self, t_s: float, comp_m: np.ndarray) -> PlantOutput:
        """Advance from t_s - dt_s to t_s holding ``comp_m`` (3,) m; the state at t_s."""
        k = self.k + 1
        if abs(k * self.dt_s - t_s) > 1e-9:
            raise CdprlError(f"ExudynStepper: expected t = {k * self.dt_s:.6f} s, got {t_s:.6f} s")
        cmd = self._commands(k, np.asarray(comp_m, float))
        st = self.plant.advance(cmd, self.dt_s)
        self.k = k
        j = min(k, self.ref.t.shape[0] - 1)
        return PlantOutput(
            ref_len_m=cmd,
            enc_len_m=st.encoders,
            tension_n=st.tensions,
            pose=st.pose,
            ref_pos_m=self.ref.pos[j, :3].copy(),
        )
