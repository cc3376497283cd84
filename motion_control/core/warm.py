"""Compile the task laws' kernels (motion_control.core.kernels) into numba's on-disk cache:
every task law, every orientation error, on a 7-DoF and a 6-DoF arm, one step each. The
environment script runs it once after installing, so no controller compiles at start.

Run: python -m motion_control.core.warm   (prints the seconds it took)
"""

from __future__ import annotations

import time

import numpy as np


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
    print(f"task-law kernels compiled or loaded in {warm():.1f} s")
