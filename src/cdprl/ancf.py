"""Flexible-cable plant: each cable a chain of 3-D ANCF cable elements (validation mode, docs/design.md §5).

Same platform, sensors and command interface as :class:`cdprl.plant.ElasticPlant` (a subclass); only the
cables and the winch drives differ.

Cable i (SI units):

* ``n_elements`` ``ObjectANCFCable`` elements (``NodePointSlope1`` nodes) along the straight line from the
  base anchor a_i to the platform anchor at the start pose; reference length L_ref,i (that line's length);
* first node held at a_i by a ``SphericalJoint`` to the ground (slope free), last node joined to the platform
  anchor b_i by a ``SphericalJoint`` (a penalty link of 1e7 N/m diverges in GA at 2 ms, docs/design.md §5);
* mass per length rho A = ``robot.cable.linear_density`` (gravity on the cable: sag), bending stiffness
  EI = ``robot.cable.bending_stiffness``;
* reeling: ANCF has no winch coordinate, so the unstretched length L0 = L_ref_pulley + u enters through the
  reference axial strain and a rescaled axial stiffness / damping (docs/design.md §5):

      eps0 = L0 / L_ref - 1 + (DA / EA) dL0/dt / L_ref,   EA' = EA L_ref / L0,   DA' = DA L_ref / L0,

  so the axial force EA' (eps - eps0) + DA' deps/dt = EA (L - L0) / L0 + DA (dL/dt - dL0/dt) / L0 is the
  elastic plant's law (the dL0/dt term in eps0 removes the damping's resistance to paying out).  The cable's
  mass stays rho A L_ref (not updated while reeling).  eps0 and EA' are updated every integration step
  (pre-step hook); DA' once per chunk, for the chunk's mid-point length (it changes by < 1 % within a
  chunk, i.e. < 0.01 N of damping force).
* ANCF cables are **not** tension-only: a slack cable transmits compression (docs/design.md §5).
* tension readout: the axial force of the last element at the platform end (+ sensor noise / bias).

What differs from the elastic plant's drive (simplified servo): the paid-out length u is kinematic, not a
coordinate with reflected drum mass and a PI velocity loop: u(t) follows the per-chunk command ramp c(t)
exactly; with the ``servo_lag`` gap it follows the position loop without feed-forward, du/dt = K_v (c - u)
(exact step solution for a ramp), i.e. the same following error v / K_v but without the drum's inertia, the
velocity loop's compliance and its integral action.  The encoders read this u as in the elastic plant.
"""

from __future__ import annotations

import math

import exudyn as exu
import numpy as np
from exudyn.itemInterface import (
    LoadMassProportional,
    MarkerBodyMass,
    MarkerBodyRigid,
    MarkerNodePosition,
    NodePointSlope1,
    ObjectANCFCable,
    ObjectJointSpherical,
)

from cdprl.kinematics import rotation_matrix
from cdprl.plant import ElasticPlant, PlantState
from cdprl.reality import TrueModel
from cdprl.robot import Robot

__all__ = ["FlexiblePlant"]


class FlexiblePlant(ElasticPlant):
    """Exudyn model with ANCF cables (``n_elements`` per cable, EigenSparse solver); see the module doc.

    Args: as :class:`cdprl.plant.ElasticPlant`, plus ``n_elements`` (config ``plant.ancf_elements``).
    """

    schedulable = False  # no recorded tensions (ANCF forces are read per element): step by step only

    def __init__(
        self,
        robot: Robot,
        true: TrueModel,
        dt: float,
        start_commands: np.ndarray,
        rng: np.random.Generator,
        n_elements: int = 4,
    ) -> None:
        if n_elements < 1:
            raise ValueError(f"FlexiblePlant: n_elements must be >= 1, got {n_elements}")
        self.n_elements = int(n_elements)
        super().__init__(robot, true, dt, start_commands, rng)

    # ---------------------------------------------------------------- model
    def _add_cables(
        self, mbs, o_ground: int, m_ground: int, pose0: np.ndarray, u0: np.ndarray, f0: np.ndarray
    ) -> None:
        r, tm = self.robot, self.true
        n_el = self.n_elements
        _, pulley0 = self._paths(pose0)
        self.l_ref = self.l0_home - pulley0  # L0 = L_ref + u (as the elastic plant)
        self.ea = tm.stiffness
        self.da = r.cable["damping_ratio"] * tm.stiffness
        rho_a = float(r.cable["linear_density"])
        ei = float(r.cable["bending_stiffness"])
        R = rotation_matrix(pose0[3:6])
        ends = pose0[:3] + tm.platform_anchors @ R.T
        self.span = np.linalg.norm(ends - tm.base_anchors, axis=1)  # L_ref,i of the ANCF chain [m]
        self.o_elems: list[list[int]] = []
        self.o_cable = []  # the last element of each cable (tension readout)
        self.n_winch, self.n_cmd = [], []
        # kinematic winch state (see module doc)
        self._u = u0.astype(float).copy()
        self.cmd, self._last_chunk = self._u.copy(), 0.0  # the winch command at the chunk's end [m]
        self._u_start, self._u_target = self._u.copy(), self._u.copy()
        self._t_chunk, self._len_chunk, self._t_last = 0.0, 1.0, 0.0
        self._t_undo, self._u_undo = 0.0, self._u  # the winches before the last step's update
        l0 = self.l_ref + self._u
        self._set: list[tuple[float, float]] = [(np.nan, np.nan)] * r.n_cables  # last (eps0, EA') set
        self._damping = (self.da * self.span / l0).tolist()  # last DA' set
        for i in range(r.n_cables):
            a, b = tm.base_anchors[i], ends[i]
            d = (b - a) / self.span[i]
            le = self.span[i] / n_el
            nodes = [
                mbs.AddNode(NodePointSlope1(referenceCoordinates=[*(a + k * le * d), *d]))
                for k in range(n_el + 1)
            ]
            elems = []
            for k in range(n_el):
                o = mbs.AddObject(
                    ObjectANCFCable(
                        nodeNumbers=[nodes[k], nodes[k + 1]],
                        length=le,
                        massPerLength=rho_a,
                        bendingStiffness=ei,
                        axialStiffness=self.ea * self.span[i] / l0[i],
                        axialDamping=self.da * self.span[i] / l0[i],
                        referenceAxialStrain=l0[i] / self.span[i] - 1.0,
                    )
                )
                m_mass = mbs.AddMarker(MarkerBodyMass(bodyNumber=o))
                mbs.AddLoad(LoadMassProportional(markerNumber=m_mass, loadVector=[0.0, 0.0, -r.gravity]))
                elems.append(o)
            m_a = mbs.AddMarker(MarkerBodyRigid(bodyNumber=o_ground, localPosition=list(a)))
            mbs.AddObject(
                ObjectJointSpherical(
                    markerNumbers=[m_a, mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[0]))]
                )
            )
            m_b = mbs.AddMarker(
                MarkerBodyRigid(
                    bodyNumber=self.o_body, localPosition=list(tm.platform_anchors[i] - self._com)
                )
            )
            mbs.AddObject(
                ObjectJointSpherical(
                    markerNumbers=[mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[-1])), m_b]
                )
            )
            self.o_elems.append(elems)
            self.o_cable.append(elems[-1])
        self._le = self.span / n_el

    def _settings(self) -> exu.SimulationSettings:
        """As the elastic plant, with the sparse solver (2-3x faster than dense here; docs/design.md §5)."""
        s = super()._settings()
        s.linearSolver.solverType = exu.LinearSolverType.EigenSparse
        return s

    # ---------------------------------------------------------------- stepping
    def start_chunk(self, enc_cmd_end: np.ndarray, duration: float, now: PlantState | None = None) -> None:
        """Ramp the (kinematic) winch command to ``enc_cmd_end`` over ``duration`` s; pulley path update;
        axial damping rescaled for the chunk's mid-point length (module doc)."""
        self._cmd_prev = self.cmd
        target = self.winch_from_commands(np.asarray(enc_cmd_end, float))
        if self.true.pulley_radius > 0.0:
            frame = self._last_frame if now is not None and now is self._last_state else self._frame()
            self.l_ref = self.l0_home - np.array(self._pulley_excess(*frame))
        self._u_start, self._u_target = self.cmd.copy(), target
        self._t_chunk, self._len_chunk = self.t, duration
        self.cmd = target
        self._last_chunk = duration
        damping = (self.da * self.span / (self.l_ref + 0.5 * (self._u + target))).tolist()
        set_parameter = self.mbs.SetObjectParameter
        for i, elems in enumerate(self.o_elems):
            if damping[i] != self._damping[i]:
                self._damping[i] = damping[i]
                for o in elems:
                    set_parameter(o, "axialDamping", damping[i])

    def _set_lengths(self, l0: np.ndarray, l0_dot: np.ndarray) -> None:
        """Reference strain and rescaled axial stiffness of every element (module doc)."""
        eps0 = (l0 / self.span - 1.0 + (self.da / self.ea) * l0_dot / self.span).tolist()
        stiffness = (self.ea * self.span / l0).tolist()
        set_parameter, last = self.mbs.SetObjectParameter, self._set
        for i, elems in enumerate(self.o_elems):
            if last[i] == (eps0[i], stiffness[i]):  # unchanged (holding): skip 2 calls per element
                continue
            last[i] = (eps0[i], stiffness[i])
            for o in elems:
                set_parameter(o, "referenceAxialStrain", eps0[i])
                set_parameter(o, "axialStiffness", stiffness[i])

    def _per_step(self, t: float) -> bool:  # type: ignore[override]
        """Pre-step hook (t = end of the step): winch position at t, then the cables' unstretched lengths."""
        start = t - self.solver.it.currentStepSize
        if start < self._t_last - 1e-12:  # a failed step retried in halves: back to its start's state
            self._t_last, self._u = self._t_undo, self._u_undo
        h = t - self._t_last
        if h <= 0.0:
            return True
        self._t_undo, self._u_undo = self._t_last, self._u
        frac = min(max((t - self._t_chunk) / self._len_chunk, 0.0), 1.0)
        du = self._u_target - self._u_start
        c = self._u_start + frac * du
        u_old = self._u
        if self.true.servo_lag:  # du/dt = K_v (c - u), c a ramp of slope v: exact step solution
            v = du / self._len_chunk
            lag = v / self.k_pos
            self._u = c - lag + (u_old - (c - v * h) + lag) * math.exp(-self.k_pos * h)
        else:
            self._u = c
        self._t_last = t
        self._set_lengths(self.l_ref + self._u, (self._u - u_old) / h)
        return True

    # ---------------------------------------------------------------- sensors
    def _winch(self) -> np.ndarray:
        return self._u.copy()

    def _tensions(self) -> np.ndarray:
        """Axial force [N] of each cable's last element at the platform end (negative = compression)."""
        out = np.empty(len(self.o_cable))
        for i, o in enumerate(self.o_cable):
            f = self.mbs.GetObjectOutputBody(
                o, exu.OutputVariableType.ForceLocal, localPosition=[float(self._le[i]), 0.0, 0.0]
            )
            out[i] = float(np.atleast_1d(f)[0])
        return out

    def _winch_indices(self, mbs) -> np.ndarray:  # kinematic winches: no winch coordinates
        return np.zeros(0, dtype=int)
