"""``cdprl bench kinematics``: batched numpy FK vs a per-pose scipy loop, and tension-distribution cost.

Robot: ipanema2_caspr.  Poses: uniform in the robot's workspace box (seed 0).  FK is warm-started the
way a tracking loop would be: from the true pose perturbed by N(0, 1 mm) per axis and N(0, 1 mrad) per
angle (larger than one 2 ms control cycle of motion at ~0.5 m/s).  The baseline is
``scipy.optimize.least_squares(method="lm")`` per pose on the same squared residuals, given the same
analytic Jacobian (the faster, fairer baseline; ``fk_scipy_numjac_*`` is the finite-difference variant
the notes measured), with xtol = ftol = gtol = 1e-12.  Both run on a subset of the same poses in the
same process; ratios, not absolute times, are the figures of merit.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy
from scipy.optimize import least_squares

from cdprl.kinematics import _residual_soa, forward_kinematics, inverse_kinematics
from cdprl.robot import load_robot
from cdprl.tension import closed_form, gravity_wrench, improved_closed_form

N_BATCH = 2000
N_SCIPY = 200
N_NUMJAC = 50


def _best_of(fn: Any, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _scipy_loop(robot: Any, lengths: np.ndarray, q0: np.ndarray, jac: str) -> tuple[float, np.ndarray]:
    out = np.empty_like(q0)
    t0 = time.perf_counter()
    for k in range(lengths.shape[0]):
        l2 = (lengths[k] ** 2)[:, None]

        def fun(x: np.ndarray, l2: np.ndarray = l2) -> np.ndarray:
            return _residual_soa(robot, x[:, None], l2, want_jac=False)[0][:, 0]

        def jacobian(x: np.ndarray, l2: np.ndarray = l2) -> np.ndarray:
            return _residual_soa(robot, x[:, None], l2)[1][:, :, 0].T

        sol = least_squares(
            fun,
            q0[k],
            jac=jacobian if jac == "analytic" else "2-point",
            method="lm",
            xtol=1e-12,
            ftol=1e-12,
            gtol=1e-12,
        )
        out[k] = sol.x
    return time.perf_counter() - t0, out


def run() -> dict[str, Any]:
    robot = load_robot("ipanema2_caspr")
    rng = np.random.default_rng(0)
    q_true = rng.uniform(robot.workspace_lower, robot.workspace_upper, (N_BATCH, 6))
    lengths = inverse_kinematics(robot, q_true)
    q0 = q_true + np.concatenate(
        [rng.normal(0.0, 1e-3, (N_BATCH, 3)), rng.normal(0.0, 1e-3, (N_BATCH, 3))], axis=-1
    )

    forward_kinematics(robot, lengths[:10], q0[:10])  # warm-up
    t_batch = _best_of(lambda: forward_kinematics(robot, lengths, q0), 3)
    q_fk, info = forward_kinematics(robot, lengths, q0, return_info=True)
    t_cold = _best_of(lambda: forward_kinematics(robot, lengths), 1)
    q_cold, info_cold = forward_kinematics(robot, lengths, return_info=True)

    t_sp, q_sp = _scipy_loop(robot, lengths[:N_SCIPY], q0[:N_SCIPY], "analytic")
    t_nj, q_nj = _scipy_loop(robot, lengths[:N_NUMJAC], q0[:N_NUMJAC], "2-point")
    rate_batch = N_BATCH / t_batch
    rate_sp = N_SCIPY / t_sp
    rate_nj = N_NUMJAC / t_nj

    # tension distribution, one pose per call (what a 2 ms control loop does), and batched
    pose = robot.home
    w = gravity_wrench(robot, pose)
    n_td = 2000
    t_cf = _best_of(lambda: [closed_form(robot, pose, w, robot.f_min, robot.f_max) for _ in range(n_td)], 3)
    t_icf = _best_of(
        lambda: [improved_closed_form(robot, pose, w, robot.f_min, robot.f_max) for _ in range(n_td)], 3
    )
    W = gravity_wrench(robot, q_true)
    t_cf_b = _best_of(lambda: closed_form(robot, q_true, W, robot.f_min, robot.f_max), 3)
    t_icf_b = _best_of(lambda: improved_closed_form(robot, q_true, W, robot.f_min, robot.f_max), 3)

    return {
        "robot": robot.name,
        "fk_start": "warm: true pose + N(0, 1 mm) position, N(0, 1 mrad) angles (tracking loop)",
        "fk_batch_poses": N_BATCH,
        "fk_batch_poses_per_s": round(rate_batch, 1),
        "fk_batch_us_per_pose": round(1e6 / rate_batch, 3),
        "fk_batch_mean_iterations": round(float(info["iterations"].mean()), 3),
        "fk_batch_converged": int(info["converged"].sum()),
        "fk_scipy_loop_poses": N_SCIPY,
        "fk_scipy_jacobian": "analytic",
        "fk_scipy_loop_poses_per_s": round(rate_sp, 1),
        "fk_speedup": round(rate_batch / rate_sp, 1),
        "fk_scipy_numjac_poses_per_s": round(rate_nj, 1),
        "fk_speedup_vs_numjac": round(rate_batch / rate_nj, 1),
        "fk_max_error_m": float(np.max(np.abs(q_fk[:, 0:3] - q_true[:, 0:3]))),
        "fk_max_error_rad": float(np.max(np.abs(q_fk[:, 3:6] - q_true[:, 3:6]))),
        "fk_scipy_max_error_m": float(np.max(np.abs(q_sp[:, 0:3] - q_true[:N_SCIPY, 0:3]))),
        "fk_scipy_numjac_max_error_m": float(np.max(np.abs(q_nj[:, 0:3] - q_true[:N_NUMJAC, 0:3]))),
        "fk_cold_poses_per_s": round(N_BATCH / t_cold, 1),
        "fk_cold_converged": int(info_cold["converged"].sum()),
        "fk_cold_max_error_m": float(np.nanmax(np.abs(q_cold[:, 0:3] - q_true[:, 0:3]))),
        "td_pose": "robot.home, gravity wrench, robot limits",
        "td_closed_form_us": round(1e6 * t_cf / n_td, 2),
        "td_improved_closed_form_us": round(1e6 * t_icf / n_td, 2),
        "td_closed_form_batch_us_per_pose": round(1e6 * t_cf_b / N_BATCH, 3),
        "td_improved_closed_form_batch_us_per_pose": round(1e6 * t_icf_b / N_BATCH, 3),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }
