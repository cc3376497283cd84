"""The loop's compiled kernels (motion_control.core.kernels) off the step path.

``warm()`` compiles them into numba's on-disk cache: every task law, every orientation error,
on a 7-DoF and a 6-DoF arm, one step each. The environment script runs it once after
installing. ``load(model)`` loads them from that cache into this process: the controller node
calls it at start, so neither its first step nor a later switch to a task law imports numba or
loads machine code in the loop (~0.3–0.5 s the first time in a process, measured). The joint
step's kernels have one signature each (arrays of any layout) and load with the rest.

Run: python -m motion_control.core.warm   (prints the seconds it took)
"""

from __future__ import annotations

import time

import numpy as np


def load(model) -> float:
    """Import numba and step each task law once on ``model`` (a RobotModel) at its reference
    configuration with the default settings, so their kernels are in this process; the
    seconds it took. A model no task law can run (fewer than 6 joints, no default frame) loads
    only numba."""
    from motion_control.core import kernels, settings
    from motion_control.core.errors import MotionControlError
    from motion_control.core.laws import TASK_LAWS

    t0 = time.perf_counter()
    kernels.compile_all()
    q = settings.reference_configuration(model)
    for name in TASK_LAWS:
        try:
            law = settings.build(model, {"controller": name}).law
        except MotionControlError:
            break
        law.torque(q, np.zeros(model.n), law.pose(q), np.zeros(6), np.zeros(6), 0.001)
    return time.perf_counter() - t0


def warm() -> float:
    """Step every task law once with every orientation error; the seconds it took."""
    t0 = time.perf_counter()
    from motion_control.core import settings
    from motion_control.core.laws import TASK_LAWS
    from motion_control.core.model import RobotModel

    for robot in ("iiwa", "xarm6"):
        model = RobotModel.from_builtin(robot)
        q = settings.reference_configuration(model)
        v = np.zeros(model.n)
        z6 = np.zeros(6)
        for law_name in TASK_LAWS:
            for orientation, frame, method in (("axis_angle", "base", 1), ("axis_angle", "ee", 1),
                                               ("quaternion", "base", 1), ("quaternion", "ee", 1),
                                               ("euler_zyx", "base", 1), ("euler_zyx", "base", 2)):
                law = settings.build(model, {"controller": law_name,
                                             "orientation_error": orientation,
                                             "task.error_frame": frame,
                                             "task.euler_method": method}).law
                law.torque(q, v, law.pose(q), z6, z6, 0.001)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"the loop's kernels compiled or loaded in {warm():.1f} s")
