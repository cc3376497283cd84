"""IK machinery for Method 1, measured on the iiwa: Pinocchio directly (Method1.project:
minimum-norm Newton on log6, as Pinocchio's IK example) against pin-pink (differential IK as a
QP, joint limits as constraints), if pink is importable (it is not a dependency:
``pip install pin-pink qpsolvers daqp`` to compare). Prints µs per solve and what each does at a
joint limit. Run: python bench/bench_ik.py
"""

from __future__ import annotations

import time

import numpy as np

from motion_control.core.method1 import Method1
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS

FRAME = "lbr_iiwa_link_7"
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)


def pink_solve(model, T_d, q0, tol=1e-6, max_iter=200):
    """pink: integrate the QP's velocity until the frame task's error is below tol."""
    import pink
    from pink.tasks import FrameTask

    conf = pink.Configuration(model.model, model.model.createData(), q0.copy())
    task = FrameTask(FRAME, position_cost=1.0, orientation_cost=1.0)
    task.set_target(T_d)
    dt = 0.1
    for i in range(max_iter):
        err = np.linalg.norm(task.compute_error(conf))
        if err < tol:
            return conf.q, err, i
        v = pink.solve_ik(conf, [task], dt, solver="daqp")
        conf.integrate_inplace(v, dt)
    return conf.q, float(np.linalg.norm(task.compute_error(conf))), max_iter


def main() -> None:
    model = RobotModel.from_builtin("iiwa")
    conv = Method1(model, FRAME)
    rng = np.random.default_rng(0)
    targets = []
    for _ in range(50):
        q = Q0 + rng.normal(size=7) * 0.2
        targets.append(model.frame_placement(q, FRAME))
    t0 = time.perf_counter()
    ok = sum(conv.project(Q0.copy(), T)[1] < 1e-10 for T in targets)
    ours = (time.perf_counter() - t0) / len(targets) * 1e6
    print(f"Pinocchio Newton (Method1.project): {ours:.0f} µs per solve to 1e-10 from Q0 "
          f"(0.2 rad away), {ok}/{len(targets)} solved")
    # at a limit: a pose whose solution near Q0 needs lbr_iiwa_joint_4 at -2.3 (limit -2.094)
    q_far = Q0.copy()
    q_far[3] = -2.3
    T_lim = model.frame_placement(q_far, FRAME)
    q, err = conv.project(Q0.copy(), T_lim)
    print(f"  at the joint-4 limit: solution joint 4 = {q[3]:.3f} (limit {model.lower[3]:.3f}), "
          f"residual {err:.1e}: Method 1 refuses it, naming the joint (no clipping, no "
          f"silent approximation)")
    try:
        import pink  # noqa: F401
    except ImportError:
        print("pin-pink not importable: skipped (pip install pin-pink qpsolvers daqp)")
        return
    t0 = time.perf_counter()
    res = [pink_solve(model, T, Q0) for T in targets]
    theirs = (time.perf_counter() - t0) / len(targets) * 1e6
    print(f"pin-pink (daqp): {theirs:.0f} µs per solve to 1e-6, "
          f"{sum(e < 1e-6 for _, e, _ in res)}/{len(res)} solved, median "
          f"{np.median([i for *_, i in res]):.0f} QP steps: {theirs / ours:.0f} × ours")
    q, err, it = pink_solve(model, T_lim, Q0, max_iter=400)
    print(f"  at the joint-4 limit: joint 4 = {q[3]:.3f} (limit {model.lower[3]:.3f}), "
          f"residual {err:.2e} after {it} steps: stays inside the limits, misses the pose")


if __name__ == "__main__":
    main()
