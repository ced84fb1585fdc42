"""The Exudyn plant: an eight-cable robot with elastic, tension-only cables driven by winch servos.

Built top to bottom in physical order (Exudyn's examples style): ground and platform, winches, cables,
servo drives, then the solver.  All numbers come from the robot YAML; the differences from the nominal
model come from its reality section (:mod:`cdprl.reality`).

Model (SI units):

* platform: rigid body (mass, inertia about the COM, COM offset), gravity -z; its Exudyn node sits at the
  COM (constant mass matrix), anchors and the reported pose refer to the platform frame;
* cable i: ``ObjectConnectorReevingSystemSprings`` from base anchor a_i to platform anchor b_i, force
  EA (L - L0)/L0 + DA (dL/dt - dL0/dt)/L0, tension-only (tanh regularisation, 1 N); its unstretched length
  L0 = L_ref + u_i follows the winch coordinate u_i (paid-out cable, m);
* winch i: coordinate u_i with the drum and motor inertia reflected to the cable (mass M_w = J/r^2);
* drive i: cascaded position loop of the servo drive: a velocity command K_v (c_i - u_i) (+ the command's
  own velocity unless ``servo_lag``) tracked by a stiff velocity loop of gain K_vel whose integral
  (updated every control chunk) holds the cable tension, so no static error remains while the following
  error v / K_v of a ramp does:  M_w u'' = -K_v K_vel (u - c) - K_vel (u' - c') + hold + cable force
  (c' left out with ``servo_lag``).  The command c_i(t) = c_i0 + v_i (t - t0) is an exact ramp per
  control chunk (the PLC interpolating between cycles).  All winches share one Exudyn node with a clock
  coordinate tau (= t: unit velocity, no force on it), and one ``ObjectGenericODE2`` carries every drive:
  the ramp's v_i tau terms are its stiffness column of tau, everything constant over a chunk (c_i0 -
  v_i t0, the feed-forward K_vel c', the hold) its force vector, so a chunk boundary sets 2 parameters
  and no Python runs inside a chunk.
* pulleys (reality gap): the cable's path over its swivelling pulley is longer than the straight span by
  the excess e_i(pose) [m], which shortens the free cable: L0 = L_ref - (e_i - e_i(start)) + u_i.  The
  drive node's coordinate is therefore the cable's q_i = u_i - E_i(t) (what the rope connector sees, with
  a constant L_ref), and the drive law for u = q + E becomes that of q tracking c - E (the term M_w E'' is
  left out: E changes by micrometres per chunk).  E(t) is piecewise linear: at each chunk boundary the
  excess of the measured pose, extrapolated linearly over the chunk from the previous boundary, is the
  value E reaches at the chunk's end (second-order error in the platform's motion over one chunk), so
  the pulley costs no parameter updates; the encoders read u = q + E.
* solver: generalized-alpha (spectral radius 0.8), modified Newton (relative / absolute tolerance 1e-5 /
  1e-4), dense LU; one ``SolveSteps`` call per episode (:meth:`ElasticPlant.run`, a callback reads the
  state at every chunk; :meth:`ElasticPlant.run_schedule`, commands known in advance, the state read back
  from Exudyn's sensors afterwards) or per chunk (:meth:`ElasticPlant.advance`).  A step whose Newton
  iteration fails is retried in halves, which stay halved to the end of the call (the steps stay on the
  chunk grid); each chunk's boundary update runs once, at the step that starts the chunk.  The boundary
  arithmetic is compiled (:mod:`cdprl.drives`).

The plant knows nothing about trajectories or policies: it takes cable-length commands in *encoder*
length (what the PLC commands) and returns sensor readings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import exudyn as exu
import numpy as np
from exudyn.itemInterface import (
    MarkerBodyRigid,
    MarkerNodeCoordinate,
    NodeGenericODE2,
    NodePointGround,
    ObjectConnectorReevingSystemSprings,
    ObjectGenericODE2,
    ObjectGround,
    SensorObject,
)
from exudyn.rigidBodyUtilities import RigidBodyInertia

from cdprl import drives
from cdprl.drives import boundary_from_node, drive_update, euler_rows, platform_frame, pulley_excess
from cdprl.errors import CdprlError
from cdprl.kinematics import inverse_kinematics, rotation_matrix
from cdprl.reality import TrueModel
from cdprl.robot import Robot
from cdprl.statics import cable_paths, static_equilibrium
from cdprl.tension import closed_form, gravity_wrench

__all__ = ["ElasticPlant", "PlantState", "Readings", "euler_xyz_from_matrix"]


@dataclass(frozen=True)
class PlantState:
    """Sensor readings and true state after a chunk (SI). Encoders/tensions as the PLC sees them."""

    t: float  # s
    pose: np.ndarray  # (6,) true platform pose [m, rad]
    encoders: np.ndarray  # (m,) encoder cable lengths [m] (nominal drum radius, quantised)
    tensions: np.ndarray  # (m,) measured tensions [N] (noise, bias)
    true_tensions: np.ndarray  # (m,) N
    winch: np.ndarray  # (m,) true paid-out length u [m]


@dataclass(frozen=True)
class Readings:
    """:class:`PlantState` fields at n instants, stacked (row i = instant i); same units."""

    t: np.ndarray  # (n,) s
    pose: np.ndarray  # (n, 6)
    encoders: np.ndarray  # (n, m)
    tensions: np.ndarray  # (n, m)
    true_tensions: np.ndarray  # (n, m)
    winch: np.ndarray  # (n, m)

    def __len__(self) -> int:
        return len(self.t)

    def head(self, n: int) -> Readings:
        """The first n readings."""
        return Readings(*(getattr(self, f.name)[:n] for f in fields(self)))

    def state(self, i: int) -> PlantState:
        return PlantState(*(getattr(self, f.name)[i] for f in fields(self)))

    @classmethod
    def stack(cls, states: list[PlantState], m: int) -> Readings:
        """Readings from a list of states (``m`` cables: the width when the list is empty)."""
        if not states:
            return cls(np.zeros(0), np.zeros((0, 6)), *(np.zeros((0, m)) for _ in range(4)))
        return cls(*(np.array([getattr(s, f.name) for s in states]) for f in fields(cls)))


def euler_xyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Angles (alpha, beta, gamma) with R = Rx(alpha) Ry(beta) Rz(gamma) (|beta| < pi/2)."""
    out = np.empty((1, 3))
    euler_rows(np.ascontiguousarray(R, dtype=float).reshape(1, 3, 3), out)
    return out[0]


_POSITION = exu.OutputVariableType.Position
_ROTATION = exu.OutputVariableType.RotationMatrix
_VELOCITY = exu.OutputVariableType.Velocity
_OMEGA = exu.OutputVariableType.AngularVelocity
_FORCE_LOCAL = exu.OutputVariableType.ForceLocal


class ElasticPlant:
    """Exudyn model of the robot with elastic cables; one instance per episode.

    Args:
        robot: the nominal model (geometry the encoders are calibrated against, servo data).
        true: the plant's true parameters (:func:`cdprl.reality.true_model`).
        dt: integration step [s] (paper: 10 ms for linear, 2 ms for circular / PLC cycle).
        start_commands: encoder-length commands (m,) [m] at t = 0; the platform starts at rest in the
            static equilibrium these commands give (encoders homed at ``robot.home``).
        rng: noise generator (tension and motion-capture noise).
    """

    def __init__(
        self, robot: Robot, true: TrueModel, dt: float, start_commands: np.ndarray, rng: np.random.Generator
    ) -> None:
        self.robot, self.true, self.dt, self.rng = robot, true, float(dt), rng
        self._pulley = true.pulley_radius > 0.0  # swivelling pulleys modelled (reality gap)
        # platform anchors, base anchors (pulley centres), swivel axes (cdprl.drives)
        self._geom = np.ascontiguousarray(
            np.stack([true.platform_anchors, true.base_anchors, np.asarray(true.pulley_axes, float)]),
            dtype=float,
        )
        m = robot.n_cables
        servo = robot.winch["servo"]
        self.k_pos = float(servo["position_gain"])  # 1/s
        self.k_vel = float(servo["velocity_gain"])  # N s/m
        self.t_int = float(servo["integral_time"])  # s
        self.enc_quantum = 2 * np.pi * robot.winch["drum_radius"] / robot.winch["encoder_counts_per_rev"]
        ea = true.stiffness

        # --- homing: platform exactly at home with the nominal closed-form pretension (calibration) ---
        home = robot.home
        f_home, ok = closed_form(robot, home, gravity_wrench(robot, home), robot.f_min, robot.f_max)
        if not ok:
            raise CdprlError(f"{robot.source}: closed form infeasible at home {home.tolist()}")
        self.enc_home = inverse_kinematics(robot, home)  # encoders read the nominal lengths at home
        path_home = self._paths(home)[0]
        self.l0_home = path_home / (1.0 + f_home / ea)  # true unstretched length at home

        # --- start: quasi-static move to the start commands ---
        u0 = self.winch_from_commands(np.asarray(start_commands, float))
        pose0, f0 = static_equilibrium(
            true.base_anchors,
            true.platform_anchors,
            self.l0_home + u0,
            ea,
            true.mass,
            true.com,
            robot.gravity,
            home,
            true.pulley_radius,
            true.pulley_axes,
        )
        self._build(pose0, u0, f0)
        self.t = 0.0
        self.m = m
        self._error = None

    _per_step: Callable[[float], None] | None = None  # hook at every step's start (t = end of step), s

    # ---------------------------------------------------------------- geometry helpers
    def _paths(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cable path lengths over the pulleys (m,) and their excess over the straight spans (m,) [m]."""
        R = rotation_matrix(pose[3:6])
        pts = pose[:3] + self.true.platform_anchors @ R.T
        lengths, _ = cable_paths(self.true.base_anchors, pts, self.true.pulley_radius, self.true.pulley_axes)
        straight = np.linalg.norm(pts - self.true.base_anchors, axis=-1)
        return lengths, lengths - straight

    def _pulley_excess(self, pos: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Excess path length over the pulleys [m] (m,) for platform position (3,) and rotation (3, 3)
        (the geometry of :func:`cdprl.statics.cable_paths` for one pose, compiled: :mod:`cdprl.drives`)."""
        out = np.empty(self.robot.n_cables)
        pos, R = np.ascontiguousarray(pos, dtype=float), np.ascontiguousarray(R, dtype=float)
        if pulley_excess(pos, R, self._geom, self.true.pulley_radius, out) >= 0:
            raise CdprlError("pulley: platform point lies within a pulley radius of a swivel axis")
        return out

    def winch_from_commands(self, enc_cmd: np.ndarray) -> np.ndarray:
        """True paid-out length u [m] that the drive reaches for encoder-length commands [m]."""
        return (enc_cmd - self.enc_home) * self.true.drum_scale

    # ---------------------------------------------------------------- model
    def _build(self, pose0: np.ndarray, u0: np.ndarray, f0: np.ndarray) -> None:
        r, tm = self.robot, self.true
        sc = exu.SystemContainer()
        mbs = sc.AddSystem()
        o_ground = mbs.AddObject(ObjectGround())
        n_ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        m_ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=n_ground, coordinate=0))

        # the body's node sits at the centre of mass (offset tm.com in the platform frame): its mass matrix is
        # then constant and Exudyn does not rebuild the system mass matrix every step (with ANCF cables that
        # rebuild costs ~25 % of a step); anchors and pose readout are shifted by the offset instead
        self._com = np.asarray(tm.com, dtype=float)
        R0 = rotation_matrix(pose0[3:6])
        inertia = RigidBodyInertia(
            mass=tm.mass, inertiaTensor=r.inertia, com=[0.0] * 3, inertiaTensorAtCOM=True
        )
        body = mbs.CreateRigidBody(
            inertia=inertia,
            referencePosition=list(pose0[:3] + R0 @ self._com),
            referenceRotationMatrix=R0,
            gravity=[0.0, 0.0, -r.gravity],
            nodeType=exu.NodeType.RotationRotationVector,
            returnDict=True,
        )
        self.o_body, self.n_body = body["bodyNumber"], body["nodeNumber"]

        self._add_cables(mbs, o_ground, m_ground, pose0, u0, f0)
        mbs.Assemble()
        # ODE2 indices of the winch coordinates: one GetODE2Coordinates call reads all of them
        self._i_winch = self._winch_indices(mbs)

        s = self._settings()
        self.sc, self.mbs, self.settings = sc, mbs, s
        self.solver = exu.MainSolverImplicitSecondOrder()
        self.solver.InitializeSolver(mbs, s)

    def _add_cables(
        self, mbs, o_ground: int, m_ground: int, pose0: np.ndarray, u0: np.ndarray, f0: np.ndarray
    ) -> None:
        """Winches, cables and drives (overridden by :class:`cdprl.ancf.FlexiblePlant`)."""
        r, tm = self.robot, self.true
        m = r.n_cables
        _, pulley0 = self._paths(pose0)
        self.l_ref = self.l0_home - pulley0  # L0 = L_ref + u ; the pulley's extra path shortens the span
        da = r.cable["damping_ratio"] * tm.stiffness
        axes = exu.Vector3DList([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
        # winches and drives: one node with the m paid-out lengths u_i and a clock coordinate tau = t (unit
        # velocity, no force acts on it), one ObjectGenericODE2 for all drives (see start_chunk):
        #   M_w u'' + K_vel (u' - v tau') + K_v K_vel (u - v tau) = K_v K_vel (c0 - v t0) + hold + cable,
        # i.e. the ramped command c(t) = c0 + v (t - t0) without command coordinates or constraints
        n_dof = m + 1
        self._n_drive_node = mbs.AddNode(
            NodeGenericODE2(
                referenceCoordinates=[0.0] * n_dof,
                initialCoordinates=[*map(float, u0), 0.0],
                initialCoordinates_t=[0.0] * m + [1.0],
                numberOfODE2Coordinates=n_dof,
            )
        )
        self._k_drive = self.k_pos * self.k_vel
        self._force = np.zeros(n_dof)
        self._K = np.zeros((n_dof, n_dof))
        self._K[np.arange(m), np.arange(m)] = self._k_drive
        damping = np.zeros((n_dof, n_dof))
        damping[np.arange(m), np.arange(m)] = self.k_vel  # velocity loop; its feed-forward is in _force
        # the drives' state, rows (cdprl.drives.drive_update): command c, previous command, previous winch u,
        # velocity-loop integral (starts holding the cable tension), E at the chunk start, E's slope,
        # previous measured excess, excess at the start e0
        self._ds = np.zeros((8, m))
        self._ds[0:3] = u0
        self._ds[3] = -f0
        self._e0 = self._ds[7]
        if self._pulley:
            self._e0[:] = self._pulley_excess(pose0[:3], rotation_matrix(pose0[3:6]))
        self._excess = np.zeros(m)  # scratch: the measured pulley excess [m]
        self._no_frame = np.eye(3)  # R when no pulleys are modelled (unused by the update)
        sc = self._scal = np.zeros(drives.SCALARS)  # per-chunk scalars of the boundary update (cdprl.drives)
        sc[drives.RADIUS], sc[drives.FF] = tm.pulley_radius if self._pulley else 0.0, float(not tm.servo_lag)
        sc[drives.KP], sc[drives.GAIN] = self.k_pos, self.k_vel / self.t_int
        sc[drives.K], sc[drives.KV] = self.k_pos * self.k_vel, self.k_vel
        self._k_col, self._f_col = self._K[:m, m], self._force[:m]  # views the drive update writes into
        self.o_drive = mbs.AddObject(
            ObjectGenericODE2(
                nodeNumbers=[self._n_drive_node],
                massMatrix=np.diag([float(r.winch["reflected_mass"])] * m + [1.0]),
                stiffnessMatrix=self._K,
                dampingMatrix=damping,
                forceVector=[*(self._k_drive * u0 - f0).tolist(), 0.0],
            )
        )
        self.n_winch, self.o_cable = [], []
        for i in range(m):
            # winch: paid-out length u_i (drum + motor inertia reflected to the cable: M_w)
            m_w = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=self._n_drive_node, coordinate=i))
            # cable from base anchor to platform anchor, unstretched length L_ref + u
            m_a = mbs.AddMarker(MarkerBodyRigid(bodyNumber=o_ground, localPosition=list(tm.base_anchors[i])))
            m_b = mbs.AddMarker(
                MarkerBodyRigid(
                    bodyNumber=self.o_body, localPosition=list(tm.platform_anchors[i] - self._com)
                )
            )
            o_c = mbs.AddObject(
                ObjectConnectorReevingSystemSprings(
                    markerNumbers=[m_a, m_b, m_w, m_ground],
                    hasCoordinateMarkers=True,
                    coordinateFactors=[1.0, 0.0],
                    stiffnessPerLength=tm.stiffness,
                    dampingPerLength=da,
                    referenceLength=float(self.l_ref[i]),
                    regularizationForce=1.0,
                    sheavesAxes=axes,
                    sheavesRadii=[0.0, 0.0],
                )
            )
            self.o_cable.append(o_c)
        # rope tensions recorded by Exudyn while a schedule runs (run_schedule: no Python reads per chunk)
        self._s_tension = [
            mbs.AddSensor(
                SensorObject(
                    objectNumber=o, outputVariableType=_FORCE_LOCAL, storeInternal=True, writeToFile=False
                )
            )
            for o in self.o_cable
        ]

    def _winch_indices(self, mbs) -> np.ndarray:
        """ODE2 indices of the winch coordinates u_i (one GetODE2Coordinates call reads all of them)."""
        return np.asarray(mbs.systemData.GetNodeLTGODE2(self._n_drive_node)[: self.robot.n_cables], dtype=int)

    def _settings(self) -> exu.SimulationSettings:
        """Solver settings: generalized-alpha, modified Newton, tolerances of docs/design.md §5."""
        s = exu.SimulationSettings()
        ti = s.timeIntegration
        ti.numberOfSteps = 1
        ti.endTime = self.dt
        ti.verboseMode = 0
        # docs/design.md §5: 1e-10 fails at kN forces.  Against 1e-10 / 1e-8 these change the test
        # line and the fastest training circle by < 1e-5 mm and < 0.001 N (2 ms steps) and save ~30 % of the
        # Newton iterations; 1e-4 / 1e-3 saves more but lets a 10 ms-step run overshoot by 6 mm
        ti.newton.relativeTolerance = 1e-5
        ti.newton.absoluteTolerance = 1e-4
        ti.generalizedAlpha.spectralRadius = 0.8
        # a step whose Newton iteration fails is retried in halves; Exudyn would double the step again after
        # 10 good ones, from wherever it is, and the steps could then straddle chunk boundaries (a chunk's
        # update must start a step: ElasticPlant._boundaries).  Halved steps stay halved to the end of the
        # solver call instead, so the steps stay on the grid (dt / 2^n)
        ti.adaptiveStepRecoverySteps = 2**30
        s.solution.file.write = False
        s.solution.sensors.active = False  # recording on only inside run_schedule
        s.parallel.numberOfThreads = 1
        s.linearSolver.solverType = exu.LinearSolverType.EXUdense
        s.show.computationTime = False
        s.show.statistics = False
        return s

    # ---------------------------------------------------------------- stepping
    def start_chunk(self, enc_cmd_end: np.ndarray, duration: float, now: PlantState | None = None) -> None:
        """At a chunk boundary: PI update of the drives; ramp the commands to ``enc_cmd_end`` (encoder
        lengths (m,) [m]) over the next ``duration`` s; pulley path.  :meth:`advance` and :meth:`run` call
        it themselves; on its own (then :meth:`solve_steps`) it times the solver without them.

        ``now``: the state at this instant if already read (saves re-reading the winches and the pose).
        """
        u = self._winch() if now is None else now.winch
        frame = None
        if self._pulley:
            # the platform frame of ``now`` (read with it), else read now (state() would draw sensor noise)
            frame = self._last_frame if now is not None and now is self._last_state else self._frame()
        target = self.winch_from_commands(np.asarray(enc_cmd_end, float))
        self._drive_update(target, duration, u, frame)

    def _drive_update(
        self, target: np.ndarray, duration: float, u: np.ndarray, frame: tuple[np.ndarray, np.ndarray] | None
    ) -> None:
        """The drives' chunk boundary (module doc; :func:`cdprl.drives.drive_update`) for paid-out targets
        (m,) [m] at the chunk's end, the winches ``u`` (m,) [m] now and the platform frame (pulleys)."""
        pos, R = frame if frame is not None else (self._com, self._no_frame)
        self._scal[drives.T], self._scal[drives.DURATION] = self.t, duration
        bad = drive_update(
            self._scal, target, u, pos, R, self._geom, self._ds, self._excess, self._k_col, self._f_col
        )
        self._set_drive(bad)

    def _set_drive(self, bad: int) -> None:
        """Hand the updated drive parameters to Exudyn (2 calls); raise for an undefined pulley geometry."""
        if bad >= 0:
            raise CdprlError(
                f"pulley: platform point of cable {bad + 1} lies within a pulley radius of its axis"
            )
        set_parameter = self.mbs.SetObjectParameter
        set_parameter(self.o_drive, "stiffnessMatrix", self._K)
        set_parameter(self.o_drive, "forceVector", self._force)

    def _excess_at(self, t: float) -> np.ndarray:
        """Pulley excess since the start E(t) (m,) [m] on the current chunk's line (module doc)."""
        return self._ds[4] + self._ds[5] * (t - self._scal[drives.E_T])

    def _steps(self, duration: float) -> int:
        n = int(round(duration / self.dt))
        if n < 1 or abs(n * self.dt - duration) > 1e-9:
            raise CdprlError(f"plant: chunk {duration} s is not a multiple of the step {self.dt} s")
        return n

    def solve_steps(self, t_end: float, n_steps: int) -> None:
        """One solver call to ``t_end`` [s] in ``n_steps`` steps with the drives as last set
        (:meth:`start_chunk`), no chunk boundary inside and no state read; :class:`PlantFailure` if the
        solver fails.  The bare solver under :meth:`advance` and :meth:`run`."""
        self.solver.it.endTime = t_end
        self.solver.it.numberOfSteps = n_steps
        try:
            ok = self.solver.SolveSteps(self.mbs, self.settings)
        except Exception as exc:  # Exudyn raises for singular Jacobians / diverging Newton
            raise PlantFailure(f"solver failure before t = {t_end:.3f} s: {exc}") from None
        if not ok and self._error is None:
            raise PlantFailure(f"solver failure before t = {t_end:.3f} s (Newton did not converge)")

    def advance(self, enc_cmd_end: np.ndarray, duration: float) -> PlantState:
        """Ramp the drive commands linearly to ``enc_cmd_end`` (encoder lengths, m) over ``duration`` s.

        One solver call per chunk (flexible, for step-by-step use such as the gymnasium env and the
        emulated PLC).  Exudyn's ``SolveSteps`` requests a new Newton Jacobian at every call (~160 us, 10x
        a step of this model); the pre-step hook withdraws that request, so the modified Newton method
        keeps its factorised Jacobian across calls exactly as within one :meth:`run` call, and updates it
        itself when the contraction is poor.
        """
        n = self._steps(duration)
        self.start_chunk(enc_cmd_end, duration)
        if not self._advance_hook:
            self.mbs.SetPreStepUserFunction(self._advance_pre_step)
            self._advance_hook = True
        self._keep_jacobian = self._has_jacobian
        self.solve_steps(self.t + duration, n)
        self._has_jacobian = True
        self.t = round(self.t + duration, 12)
        return self.state()

    _advance_hook = False  # the advance() pre-step hook is installed
    _has_jacobian = False  # a factorised Newton Jacobian exists (after the first solver call)
    _keep_jacobian = False  # withdraw SolveSteps' Jacobian request at the next step

    def _advance_pre_step(self, mbs, t: float) -> bool:
        if self._keep_jacobian:
            self.solver.conv.jacobianUpdateRequested = False
            self._keep_jacobian = False
        if self._per_step is not None:
            self._per_step(t)
        return True

    def _boundaries(self, t0: float, chunk: float, n_chunks: int) -> Callable[[float], int]:
        """For a pre-step hook (t = the end of the step about to be solved): the index k of the chunk
        boundary t0 + k chunk at which the step starts, the first time such a step is tried, else -1.

        A step whose Newton iteration fails is retried by Exudyn in halves (pre-step hook called again from
        the same start): the boundary's update must run once, with the state at the boundary, and not again
        for a retry or for the second half starting mid-chunk.  A step that starts beyond the next boundary
        (the step sequence off the chunk grid) raises :class:`PlantFailure`: never a late update.
        """
        it, nxt = self.solver.it, [0]

        def boundary(t: float) -> int:
            k = nxt[0]
            if k >= n_chunks:
                return -1
            start, t_k = t - it.currentStepSize, t0 + k * chunk
            if start < t_k - 1e-9:
                return -1  # inside a chunk, or a retry of a boundary already done
            if start > t_k + 1e-9:
                raise PlantFailure(
                    f"solver step from t = {start:.6f} s skipped the chunk boundary {t_k:.6f} s"
                )
            nxt[0] = k + 1
            return k

        return boundary

    def _solve_chunks(
        self, on_boundary: Callable[[int], None], t0: float, chunk: float, n_chunks: int
    ) -> PlantFailure | None:
        """One solver call over ``n_chunks`` chunks from t0, ``on_boundary(k)`` called from the pre-step
        hook at the start of chunk k (:meth:`_boundaries`; the flexible plant's per-step update after it).
        Returns the solver failure that ended the call early, else None; any other exception raised in the
        hook stops the call and is re-raised here."""
        boundary = self._boundaries(t0, chunk, n_chunks)
        per_step = self._per_step
        self._error = None

        def pre_step(mbs, t: float) -> bool:
            try:
                k = boundary(t)
                if k >= 0:
                    on_boundary(k)
                if per_step is not None:  # subclasses that update the model every step (flexible cables)
                    per_step(t)
            except BaseException as exc:
                self._error = exc
                return False
            return True

        self.mbs.SetPreStepUserFunction(pre_step)
        self._advance_hook = False
        failure: PlantFailure | None = None
        try:
            self.solve_steps(t0 + n_chunks * chunk, n_chunks * self._steps(chunk))
        except PlantFailure as exc:
            failure = exc
        finally:
            self.mbs.SetPreStepUserFunction(0)
        self._has_jacobian = True
        if isinstance(self._error, PlantFailure):
            return self._error
        if self._error is not None:
            raise self._error
        return failure

    def run(
        self, n_chunks: int, chunk: float, on_chunk: Callable[[int, PlantState], np.ndarray]
    ) -> PlantState:
        """Simulate ``n_chunks`` chunks in one solver call; ``on_chunk(k, state_at_t_k)`` returns the
        encoder-length command for the end of chunk k.  It is called for k = 0 .. n_chunks - 1 from a
        pre-step hook (no per-chunk solver start-up cost, the fast path for rollouts).  An exception raised
        by ``on_chunk`` stops the simulation and is re-raised here.  Returns the state at the end.
        """
        t0 = self.t

        def on_boundary(k: int) -> None:
            self.t = round(t0 + k * chunk, 12)
            now = self.state()
            self.start_chunk(on_chunk(k, now), chunk, now)

        failure = self._solve_chunks(on_boundary, t0, chunk, n_chunks)
        if failure is not None:
            raise failure
        self.t = round(t0 + n_chunks * chunk, 12)
        return self.state()

    schedulable = True  # run_schedule is available (the flexible plant has no recorded tensions)

    def run_schedule(
        self, commands: np.ndarray, chunk: float, every: int, noise: np.ndarray | None
    ) -> tuple[Readings, PlantFailure | None]:
        """Simulate ``len(commands)`` chunks in one solver call with every command known in advance.

        ``commands[k]``: the encoder-length command (m,) [m] for the end of chunk k (open loop, or a
        compensation decided from the reference alone).  Python runs at each chunk boundary only for the
        plant's own feedback (drive integral, pulley excess); the tensions are recorded by Exudyn sensors
        and read back at the end.  Returns the readings at chunk boundaries 0, ``every``, 2 ``every``, ...
        and, if the run completes, at its end, with ``noise[i]`` the tension noise (m,) [N] of reading i
        (None: no noise), so that the caller can draw it in the order of the step-by-step path: the
        readings are then the same bits as :meth:`state` at those instants of :meth:`run`.  Second value:
        the solver failure that ended the run early, else None (the readings up to it stay valid).
        Needs a fresh plant (t = 0).
        """
        if not self.schedulable:
            raise CdprlError(f"run_schedule: not available for {type(self).__name__} (step by step: run)")
        if self.t != 0.0:
            raise CdprlError(f"run_schedule: needs a fresh plant (t = 0), not t = {self.t} s")
        n, m = len(commands), self.m
        targets = self.winch_from_commands(np.asarray(commands, float))
        rows = n // every + 1  # readings at the boundaries 0, every, ... and the end
        t_r, pos_r, rot_r, u_r = (
            np.zeros(rows),
            np.zeros((rows, 3)),
            np.zeros((rows, 3, 3)),
            np.zeros((rows, m)),
        )
        done = [0]  # readings taken at boundaries
        mbs, node, com, sc, geom, ds = self.mbs, self.n_body, self._com, self._scal, self._geom, self._ds
        get_q, get, idx, excess, k_col, f_col = (
            mbs.systemData.GetODE2Coordinates,
            mbs.GetNodeOutput,
            self._i_winch,
            self._excess,
            self._k_col,
            self._f_col,
        )
        scratch = np.zeros(3), np.zeros((3, 3)), np.zeros(m)

        def on_boundary(k: int) -> None:
            self.t = sc[drives.T] = round(k * chunk, 12)
            sc[drives.DURATION] = chunk
            i, sub = divmod(k, every)
            pos, R, u = (pos_r[i], rot_r[i], u_r[i]) if sub == 0 else scratch
            bad = boundary_from_node(
                sc, targets[k], get_q(), idx, get(node, _POSITION), get(node, _ROTATION), com, geom, ds,
                excess, k_col, f_col, pos, R, u,
            )  # fmt: skip
            if sub == 0:
                t_r[i] = self.t
                done[0] = i + 1
            self._set_drive(bad)

        sensors = self.settings.solution.sensors
        sensors.active, sensors.writePeriod = True, every * chunk
        try:
            failure = self._solve_chunks(on_boundary, 0.0, chunk, n)
        finally:
            sensors.active = False
        r = done[0]
        if failure is None:  # the end
            self.t = t_r[r] = round(n * chunk, 12)
            pos_r[r], rot_r[r] = self._frame()
            u_r[r] = self._winch()
            r += 1
        recorded = [mbs.GetSensorStoredData(s) for s in self._s_tension]
        if len(recorded[0]) < r or np.abs(recorded[0][:r, 0] - t_r[:r]).max(initial=0.0) > 1e-9:
            raise CdprlError(f"run_schedule: the recorded tensions miss chunk boundaries (step {self.dt} s)")
        f = np.column_stack([x[:r, 1] for x in recorded])
        z = None if noise is None else noise[:r]
        return self._readings(t_r[:r], pos_r[:r], rot_r[:r], u_r[:r], f, z), failure

    # ---------------------------------------------------------------- sensors
    def _frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Platform position (3,) [m] (its reference point, not the COM node) and rotation matrix (3, 3)."""
        mbs, n = self.mbs, self.n_body
        pos, R = np.empty(3), np.empty((3, 3))
        platform_frame(mbs.GetNodeOutput(n, _POSITION), mbs.GetNodeOutput(n, _ROTATION), self._com, pos, R)
        return pos, R

    def _pose(self) -> np.ndarray:
        pos, R = self._frame()
        return np.concatenate([pos, euler_xyz_from_matrix(R)])

    def _winch(self) -> np.ndarray:
        """Paid-out lengths u = q + E(t) [m] (the drive coordinates q have reference 0; module doc)."""
        q = np.asarray(self.mbs.systemData.GetODE2Coordinates())[self._i_winch]
        return q + self._excess_at(self.t)

    def _tensions(self) -> np.ndarray:
        """True cable tensions [N] (axial spring force of each rope)."""
        get = self.mbs.GetObjectOutput
        return np.array([get(o, _FORCE_LOCAL) for o in self.o_cable])

    def velocity(self) -> np.ndarray:
        """True velocity (3,) [m/s] of the platform's reference point: v_com - omega x (R com)."""
        mbs, n = self.mbs, self.n_body
        _, R = self._frame()
        w = np.asarray(mbs.GetNodeOutput(n, _OMEGA))
        return np.asarray(mbs.GetNodeOutput(n, _VELOCITY)) - np.cross(w, R @ self._com)

    _last_state: PlantState | None = None
    _last_frame: tuple[np.ndarray, np.ndarray] | None = None

    def state(self) -> PlantState:
        """The sensor readings now (draws the tension noise)."""
        frame = self._last_frame = self._frame()
        st = self._last_state = self._reading(
            self.t, frame, self._winch(), self._tensions(), self.tension_noise()
        )
        return st

    def tension_noise(self, rows: int | None = None) -> np.ndarray | None:
        """The tension sensors' noise [N] of one reading (m,), or of ``rows`` readings (rows, m): the same
        draws as that many single calls; None without noise (draws nothing).  Each :meth:`state` draws one;
        a caller of :meth:`run_schedule` draws them itself, in the order of the step-by-step path."""
        sigma = self.true.tension_sigma
        if sigma <= 0:
            return None
        return self.rng.normal(size=self.m if rows is None else (rows, self.m)) * sigma

    _tension_noise = tension_noise  # the name before it was public

    def _reading(
        self,
        t: float,
        frame: tuple[np.ndarray, np.ndarray],
        u: np.ndarray,
        f: np.ndarray,
        noise: np.ndarray | None,
    ) -> PlantState:
        """Sensor readings from the true state: platform frame, winches u [m], rope tensions f [N]."""
        pos, R = frame
        return PlantState(
            t=t,
            pose=np.concatenate([pos, euler_xyz_from_matrix(R)]),
            encoders=self._encoders(u),
            tensions=self._measured(f, noise),
            true_tensions=f,
            winch=u,
        )

    def _readings(
        self,
        t: np.ndarray,
        pos: np.ndarray,
        R: np.ndarray,
        u: np.ndarray,
        f: np.ndarray,
        noise: np.ndarray | None,
    ) -> Readings:
        """:meth:`_reading` for n instants at once: t (n,), pos (n, 3), R (n, 3, 3), u and f (n, m)."""
        angles = np.empty((len(t), 3))
        euler_rows(R, angles)
        return Readings(t, np.hstack([pos, angles]), self._encoders(u), self._measured(f, noise), f, u)

    def _encoders(self, u: np.ndarray) -> np.ndarray:
        """Encoder lengths [m] (..., m) for paid-out lengths u: nominal drum radius, quantised."""
        q = self.enc_quantum
        return self.enc_home + np.round(u / self.true.drum_scale / q) * q

    def _measured(self, f: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
        """Measured tensions [N] (..., m) for true tensions f: relative bias, plus the noise draw."""
        meas = f * (1.0 + self.true.tension_bias)
        return meas if noise is None else meas + noise


class PlantFailure(CdprlError):
    """The solver failed (diverged / singular); the episode must end with this reason."""
