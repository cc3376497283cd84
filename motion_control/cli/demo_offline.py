"""The demo without ROS: each joint-space law tracks the same motion on the iiwa in pybullet."""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from motion_control.cli import help_text
from motion_control.core.gains import make_gains
from motion_control.core.laws import JOINT_LAWS, make_law
from motion_control.core.loop import ControlLoop
from motion_control.core.metrics import joint_segment, table
from motion_control.core.model import Mismatch, RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from sim_bridge.closed_loop import run, sinusoid
from sim_bridge.world import World, WorldConfig

Q0 = np.array(BUILTIN_ROBOTS["iiwa"].home)
AMPLITUDE = np.array([0.3, 0.2, 0.3, 0.25, 0.4, 0.4, 0.5])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=help_text(__doc__))
    ap.add_argument("--duration", type=float, default=4.0, help="sim seconds per law")
    args = ap.parse_args(argv)
    model = RobotModel.from_builtin("iiwa")
    m_diag = np.diag(model.mass_matrix(Q0))
    omega = 20.0
    model_free = make_gains(7, kp=omega**2 * m_diag, kv=2 * omega * m_diag,
                            ki=0.3 * omega**3 * m_diag)
    computed = make_gains(7, natural_frequency=omega, ki=0.3 * omega**3)
    ref = sinusoid(Q0, AMPLITUDE, 0.5)
    rows = []
    for name in JOINT_LAWS:
        gains = computed if "inverse_dynamics" in name else model_free
        law = make_law(name, model, gains, mismatch=Mismatch(mass_scale=0.8))
        loop = ControlLoop(law)
        with World(WorldConfig(str(builtin_urdf_path("iiwa")), initial_positions=Q0)) as w:
            t0 = time.perf_counter()
            r = run(w, loop, ref, args.duration)
            wall = time.perf_counter() - t0
        rows.append(joint_segment(name, r.t, r.e, loop.saturations, len(r.t), wall))
        print(f"  {name:30s} max ‖e‖ {rows[-1].max_error:.3e} rad", file=sys.stderr)
    print(table(rows))
    sane = all(s.max_error < 0.5 for s in rows)
    return 0 if sane else 1


if __name__ == "__main__":
    sys.exit(main())
