"""Method 1 against Method 2 on the iiwa: what "requires significant computing power" costs here.

Method 1 converts a task trajectory once, when it arrives (IK warm-started sample to sample,
rates analytic or numerical), then each control step samples a joint trajectory and runs a
joint law. Method 2 runs a task law every step. All in µs, measured in this run, with the bare
pin.rnea beside them as the baseline.
Run: python bench/bench_method1.py
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from motion_control.core.gains import make_gains
from motion_control.core.laws import make_law
from motion_control.core.laws.task_base import default_task_config
from motion_control.core.loop import ControlLoop
from motion_control.core.method1 import Method1
from motion_control.core.model import RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS
from motion_control.core.task_trajectory import TaskPoint, TaskTrajectory
from motion_control.core.trajectory import Point, Reference
from sim_bridge.closed_loop import task_circle

FRAME = "lbr_iiwa_link_7"
Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)


def per_call_us(fn, args, rounds=5) -> float:
    best = []
    for _ in range(rounds):
        t0 = time.perf_counter_ns()
        for a in args:
            fn(*a)
        best.append((time.perf_counter_ns() - t0) / len(args) / 1e3)
    return float(np.median(best))


def main() -> None:
    model = RobotModel.from_builtin("iiwa")
    m, d = model.model, model.data
    sample = task_circle(model.frame_placement(Q0, FRAME))
    conv = Method1(model, FRAME)
    rnea = per_call_us(lambda q: pin.rnea(m, d, q, Q0 * 0, Q0 * 0), [(Q0,)] * 2000)
    print(f"iiwa, bare pin.rnea {rnea:.2f} µs")
    for rates in ("analytic", "numerical"):
        runs = []
        for _ in range(3):
            t0 = time.perf_counter()
            s = conv.convert(sample, 0.0, 2.0, 0.005, Q0, rates=rates)
            runs.append((time.perf_counter() - t0) / len(s.t) * 1e6)
        print(f"Method 1 conversion, {rates:9s}: {np.median(runs):7.1f} µs per 5 ms sample "
              f"({np.median(runs) * len(s.t) / 1e3:.0f} ms for this 2 s circle, once) = "
              f"{np.median(runs) / rnea:.0f} × rnea")
    s = conv.convert(sample, 0.0, 2.0, 0.005, Q0)
    ref = Reference(model.joint_names, Q0)
    ref.start(model.joint_names, [Point(s.q[k], s.v[k], s.a[k], s.t[k])
                                  for k in range(1, len(s.t))], 0.0, 0.0)
    times = np.linspace(0.0, 2.0, 2000)
    loop1 = ControlLoop(make_law("inverse_dynamics", model, make_gains(7, natural_frequency=20.0)))
    states = []
    for t in times:
        q_d, v_d, a_d = ref.sample(t)
        states.append((q_d + 0.001, v_d, t))

    law2 = make_law("task_inverse_dynamics", model, make_gains(7, natural_frequency=20.0),
                    task=default_task_config(model, FRAME))
    law2.hold_posture(Q0)
    loop2 = ControlLoop(law2)

    # the node's task reference: a TaskTrajectory through knots every 0.1 s
    knots = [TaskPoint(sample(t)[0].translation.tolist(),
                       pin.Quaternion(sample(t)[0].rotation).coeffs().tolist(),
                       sample(t)[1].tolist(), sample(t)[2].tolist(), t)
             for t in np.arange(0.1, 2.01, 0.1)]
    task_ref = TaskTrajectory(knots, 0.0, 0.0, sample(0.0))
    u_jref = per_call_us(lambda q, v, t: ref.sample(t), states)
    u_tref = per_call_us(lambda q, v, t: task_ref.sample(t), states)
    u1 = per_call_us(lambda q, v, t: loop1.step(q, v, *ref.sample(t), 0.001), states)
    u2 = per_call_us(lambda q, v, t: loop2.step(q, v, *task_ref.sample(t), 0.001), states)
    print(f"per control step, Method 1 (joint reference + inverse_dynamics): {u1:.1f} µs = "
          f"{u1 / rnea:.1f} × rnea (the reference sample alone {u_jref:.1f} µs)")
    print(f"per control step, Method 2 (task reference + task_inverse_dynamics): {u2:.1f} µs = "
          f"{u2 / rnea:.1f} × rnea (the reference sample alone {u_tref:.1f} µs)")


if __name__ == "__main__":
    main()
