"""Median µs per control step for every law on the iiwa, as a ratio to the bare Pinocchio
calls the law needs, measured interleaved with them in this run (task laws: targets 30 µs for
task_inverse_dynamics, 40 µs for se3_inverse_dynamics).

A step is ControlLoop.step: shape check, the law, the finiteness check, the effort clamp.
Run: python bench/bench_laws.py [--steps N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from motion_control.core.gains import make_gains
from motion_control.core.laws import JOINT_LAWS, TASK_LAWS, make_law
from motion_control.core.laws.task_base import default_task_config
from motion_control.core.loop import ControlLoop
from motion_control.core.model import Mismatch, RobotModel
from motion_control.core.robots import BUILTIN_ROBOTS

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
    pmodel, data = model.model, model.data  # Pinocchio's model and data
    rng = np.random.default_rng(0)
    states = []
    for _ in range(1000 + BATCH):
        q = pin.randomConfiguration(pmodel) * 0.5
        states.append((q, rng.normal(size=7), q + rng.normal(size=7) * 0.01,
                       rng.normal(size=7) * 0.1, rng.normal(size=7), 0.001))
    repeats = max(args.steps // BATCH, 20)
    bare = {
        "none": lambda q, v, qd, vd, ad, dt: None,
        "rnea": lambda q, v, qd, vd, ad, dt: pin.rnea(pmodel, data, q, v, ad),
        "gravity": lambda q, v, qd, vd, ad, dt: pin.computeGeneralizedGravity(pmodel, data, q),
        "coriolis+rnea": lambda q, v, qd, vd, ad, dt: (
            pin.computeCoriolisMatrix(pmodel, data, q, v), pin.rnea(pmodel, data, q, v, ad)),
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
        b = needs[name]
        us, b_us, rnea_us = interleaved(
            [loop.step, bare[b], bare["rnea"]], states, max(repeats // ROUNDS, 20))
        ratio = f"{us / b_us:6.2f}" if b != "none" else "     -"
        print(f"{name:30s} {us:8.2f} {b:>14s} {b_us:8.2f} {ratio} {us / rnea_us:7.2f}")
    guard_bench(model, gains, states, repeats)
    task_bench(model, gains, states, repeats, bare_us["rnea"])


ROUNDS = 5


def interleaved(fns, states, repeats: int) -> list[float]:
    """Median µs per call of each of ``fns``, measured in ROUNDS interleaved rounds (machine
    noise falls on all alike): the median of each one's round medians."""
    rounds = [[median_us(fn, states, repeats) for fn in fns] for _ in range(ROUNDS)]
    return [float(np.median([r[i] for r in rounds])) for i in range(len(fns))]


class _NoGuard:
    """The divergence guard's interface doing nothing: the step without the guard."""

    started = True
    free = float("inf")

    def observe(self, saturated, dt):
        return False

    def check_speed(self, v):
        pass


def guard_bench(model: RobotModel, gains, states, repeats: int) -> None:
    """The divergence guard's cost per step: inverse_dynamics with and without it, interleaved
    (5 rounds each) so machine noise falls on both alike; the median difference."""
    law = make_law("inverse_dynamics", model, gains)
    with_guard, without = ControlLoop(law), ControlLoop(law)
    without.guard = _NoGuard()
    a, b = [], []
    for _ in range(5):
        a.append(median_us(with_guard.step, states, repeats))
        b.append(median_us(without.step, states, repeats))
    print(f"\ndivergence guard: inverse_dynamics step {np.median(a):.2f} µs with it, "
          f"{np.median(b):.2f} µs without: {np.median(a) - np.median(b):.2f} µs per step")


def task_bench(model: RobotModel, gains, states, repeats: int, rnea_us: float) -> None:
    """The task laws (7-DoF: damped inverse and null-space posture included)."""
    pmodel, data = model.model, model.data  # Pinocchio's model and data
    frame = BUILTIN_ROBOTS["iiwa"].task_frame
    fid = model.frame_id(frame)
    z = np.zeros(model.n)
    rng = np.random.default_rng(1)
    task_states = []
    for q, v, *_ in states:
        T = model.frame_placement(q, frame)
        T.translation += rng.normal(size=3) * 0.01
        task_states.append((q, v, T, rng.normal(size=6) * 0.1, rng.normal(size=6), 0.001))

    def kinematics(q, v, ref, acceleration):
        pin.forwardKinematics(pmodel, data, q, v, z)
        pin.updateFramePlacement(pmodel, data, fid)
        pin.computeJointJacobians(pmodel, data)
        pin.getFrameJacobian(pmodel, data, fid, ref)
        pin.getFrameVelocity(pmodel, data, fid, ref)
        acceleration(pmodel, data, fid, ref)

    def bare_task_id(q, v, T, V, A, dt):
        kinematics(q, v, pin.LOCAL_WORLD_ALIGNED, pin.getFrameClassicalAcceleration)
        pin.rnea(pmodel, data, q, v, z)

    def bare_se3(q, v, T, V, A, dt):
        kinematics(q, v, pin.LOCAL, pin.getFrameAcceleration)
        pin.log6(pin.SE3.Identity())
        pin.computeMinverse(pmodel, data, q)
        pin.rnea(pmodel, data, q, v, z)

    def bare_pd(q, v, T, V, A, dt):
        pin.forwardKinematics(pmodel, data, q, v)
        pin.updateFramePlacement(pmodel, data, fid)
        pin.computeJointJacobians(pmodel, data)
        pin.getFrameJacobian(pmodel, data, fid, pin.LOCAL_WORLD_ALIGNED)
        pin.getFrameVelocity(pmodel, data, fid, pin.LOCAL_WORLD_ALIGNED)
        pin.computeGeneralizedGravity(pmodel, data, q)
        pin.crba(pmodel, data, q)

    bare = {"task_pd_gravity": bare_pd, "task_inverse_dynamics": bare_task_id,
            "se3_inverse_dynamics": bare_se3}
    print(f"\ntask laws, iiwa frame {frame} (7 joints: damped inverse + null-space posture)")
    print(f"{'law':30s} {'µs/step':>8s} {'bare µs':>8s} {'ratio':>6s} {'÷ rnea':>7s}")
    for name in TASK_LAWS:
        law = make_law(name, model, gains, task=default_task_config(model, frame))
        loop = ControlLoop(law)
        us, b = interleaved([loop.step, bare[name]], task_states, max(repeats // ROUNDS, 20))
        print(f"{name:30s} {us:8.2f} {b:8.2f} {us / b:6.2f} {us / rnea_us:7.2f}")


if __name__ == "__main__":
    main()
