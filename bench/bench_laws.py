"""Median µs per control step for every joint-space law on the iiwa, as a ratio to the bare
Pinocchio calls the law needs, all measured in this run.

A step is ControlLoop.step: shape check, the law, the finiteness check, the effort clamp.
Run: python bench/bench_laws.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from motion_control.gains import make_gains
from motion_control.laws import JOINT_LAWS, make_law
from motion_control.loop import ControlLoop
from motion_control.model import Mismatch, RobotModel

BATCH = 50


def median_us(fn, states, repeats: int) -> float:
    """Median over batches of BATCH calls of the time per call, in µs."""
    times = []
    k = len(states)
    for r in range(repeats):
        args = states[(r * BATCH) % k:(r * BATCH) % k + BATCH]
        t0 = time.perf_counter_ns()
        for a in args:
            fn(*a)
        times.append((time.perf_counter_ns() - t0) / len(args) / 1e3)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=20000, help="calls per measurement")
    args = ap.parse_args()
    model = RobotModel.from_builtin("iiwa")
    m, d = model.model, model.data
    rng = np.random.default_rng(0)
    states = []
    for _ in range(1000 + BATCH):
        q = pin.randomConfiguration(m) * 0.5
        states.append((q, rng.normal(size=7), q + rng.normal(size=7) * 0.01,
                       rng.normal(size=7) * 0.1, rng.normal(size=7), 0.001))
    repeats = max(args.steps // BATCH, 20)
    bare = {
        "none": lambda q, v, qd, vd, ad, dt: None,
        "rnea": lambda q, v, qd, vd, ad, dt: pin.rnea(m, d, q, v, ad),
        "gravity": lambda q, v, qd, vd, ad, dt: pin.computeGeneralizedGravity(m, d, q),
        "coriolis+rnea": lambda q, v, qd, vd, ad, dt: (pin.computeCoriolisMatrix(m, d, q, v),
                                                         pin.rnea(m, d, q, v, ad)),
    }
    needs = {"pd": "none", "pid": "none", "pd_gravity": "gravity", "pd_feedforward": "rnea",
             "pd_plus": "coriolis+rnea", "inverse_dynamics": "rnea",
             "approximate_inverse_dynamics": "rnea", "pid_inverse_dynamics": "rnea"}
    bare_us = {k: median_us(f, states, repeats) for k, f in bare.items()}
    gains = make_gains(7, kp=100.0, kv=20.0, ki=10.0)
    print(f"iiwa, {repeats * BATCH} steps per law; bare pin.rnea = {bare_us['rnea']:.2f} µs "
          f"(call overhead alone {bare_us['none']:.2f} µs)")
    print(f"{'law':30s} {'µs/step':>8s} {'bare calls':>14s} {'bare µs':>8s} {'ratio':>6s} "
          f"{'÷ rnea':>7s}")
    for name in JOINT_LAWS:
        law = make_law(name, model, gains, mismatch=Mismatch(mass_scale=0.9))
        loop = ControlLoop(law)
        us = median_us(loop.step, states, repeats)
        b = needs[name]
        ratio = f"{us / bare_us[b]:6.2f}" if b != "none" else "     -"
        print(f"{name:30s} {us:8.2f} {b:>14s} {bare_us[b]:8.2f} {ratio} "
              f"{us / bare_us['rnea']:7.2f}")


if __name__ == "__main__":
    main()
