"""The bare realtime baseline: the loop of sim_bridge + motion_controller in realtime mode with
nothing of this package in it. bench_realtime.py runs it beside ours, in the same run.

sim: pybullet iiwa (the same URDF, torque control, gravity), stepped at absolute 1 ms deadlines
on the executor's own thread (spin_once up to the next deadline), publishing a JointState after
each step and counting, at each step, whether the answer to the previous state had come.
ctrl: a subscription callback computing computed torque with pin.rnea and publishing a
Float64MultiArray labelled with the state's stamp (ns), as ours is. both: the two in one
process and one executor (as sim_and_controller).

  python bench/bare_realtime.py ctrl & python bench/bare_realtime.py sim --seconds 10
With ``sim --lockstep`` the sim steps on each answer instead (the bare lockstep loop) and
prints its steps/s.
sim prints one line: steps, missed periods (answer not back by the next step, plus periods
stepped more than one period late), median and p99 state->command latency (µs), and its
process's CPU time per step (µs); ctrl prints its CPU time per state answered when stopped.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time

import numpy as np
import pinocchio as pin
import pybullet as p
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path
from motion_control.ros.run import close, make_executor

PERIOD = 0.001
NAMES = list(BUILTIN_ROBOTS["iiwa"].joints)
Q0 = list(BUILTIN_ROBOTS["iiwa"].home)


class Sim:
    """pybullet iiwa behind /bare/joint_states and /bare/commands."""

    def __init__(self, node) -> None:
        self.client = p.connect(p.DIRECT)
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(PERIOD, physicsClientId=c)
        self.body = p.loadURDF(str(builtin_urdf_path("iiwa")), useFixedBase=True,
                               flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
        by_name = {p.getJointInfo(self.body, j, physicsClientId=c)[1].decode(): j
                   for j in range(p.getNumJoints(self.body, physicsClientId=c))}
        self.idx = [by_name[j] for j in NAMES]
        for j, q in zip(self.idx, Q0, strict=True):
            p.resetJointState(self.body, j, q, 0.0, physicsClientId=c)
            p.setJointMotorControl2(self.body, j, p.VELOCITY_CONTROL, force=0.0,
                                    physicsClientId=c)
        self.tau = [0.0] * 7
        self.msg = JointState(name=NAMES)
        self.pub = node.create_publisher(JointState, "/bare/joint_states", 10)
        node.create_subscription(Float64MultiArray, "/bare/commands", self.on_command, 10)
        self.answered, self.t_sent = True, 0.0
        self.steps = self.missed = self.late = 0
        self.latency: list[float] = []
        self.lockstep = False

    def on_command(self, msg) -> None:
        if self.lockstep and msg.layout.dim[0].label != str(self.steps * 1_000_000):
            return  # answers a state already stepped past (a re-offer's second answer)
        self.tau = msg.data.tolist()
        if not self.answered:
            self.answered = True
            self.latency.append((time.perf_counter() - self.t_sent) * 1e6)
            if self.lockstep:  # the next step on the answer, as sim_bridge's lockstep mode
                self.tick()

    def tick(self) -> None:
        c = self.client
        if not self.answered:
            self.missed += 1
        p.setJointMotorControlArray(self.body, self.idx, p.TORQUE_CONTROL, forces=self.tau,
                                    physicsClientId=c)
        p.stepSimulation(physicsClientId=c)
        self.steps += 1
        states = p.getJointStates(self.body, self.idx, physicsClientId=c)
        ns = self.steps * 1_000_000
        self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        self.msg.position = [s[0] for s in states]
        self.msg.velocity = [s[1] for s in states]
        self.pub.publish(self.msg)
        self.answered, self.t_sent = False, time.perf_counter()  # as SimCore: after the publish


class Ctrl:
    """τ = M(q)(Kp e + Kd ė) + h(q, q̇) by pin.rnea, holding Q0, answering every state."""

    def __init__(self, node) -> None:
        self.model = pin.buildModelFromUrdf(str(builtin_urdf_path("iiwa")))
        self.data = self.model.createData()
        self.q_d = np.array(Q0)
        self.pub = node.create_publisher(Float64MultiArray, "/bare/commands", 10)
        self.msg = Float64MultiArray()
        self.answers = MultiArrayDimension()  # label: the state's stamp (ns), as ours
        self.msg.layout.dim = [self.answers]
        self.states, self.cpu0 = 0, 0.0
        node.create_subscription(JointState, "/bare/joint_states", self.on_state, 10)

    def on_state(self, msg) -> None:
        if self.states == 0:
            self.cpu0 = time.process_time()
        self.states += 1
        stamp = msg.header.stamp
        self.answers.label = str(stamp.sec * 1_000_000_000 + stamp.nanosec)
        q, v = np.asarray(msg.position), np.asarray(msg.velocity)
        a = 400.0 * (self.q_d - q) - 40.0 * v
        self.msg.data = pin.rnea(self.model, self.data, q, v, a).tolist()
        self.pub.publish(self.msg)


def spin_to_deadlines(ex, sim: Sim, seconds: float) -> None:
    """Step at absolute deadlines k·PERIOD, serving callbacks in between on this thread."""
    deadline = time.perf_counter() + PERIOD
    end = time.perf_counter() + seconds
    while rclpy.ok() and deadline < end:
        delay = deadline - time.perf_counter()
        if delay > 0:
            ex.spin_once(timeout_sec=delay)
            continue
        if -delay > PERIOD:
            sim.late += 1
        sim.tick()
        deadline += PERIOD


def lockstep_rate(ex, sim: Sim, warmup: float, seconds: float) -> float:
    """Steps/s when each step waits for the answer to the previous state (a lost one is
    offered again after 0.1 s)."""
    sim.lockstep = True
    sim.tick()
    for duration in (warmup, seconds):
        n0, t0 = sim.steps, time.monotonic()
        while time.monotonic() - t0 < duration:
            ex.spin_once(timeout_sec=0.1)
            if not sim.answered and time.perf_counter() - sim.t_sent > 0.1:  # lost: again
                sim.t_sent = time.perf_counter()
                sim.pub.publish(sim.msg)
    return (sim.steps - n0) / (time.monotonic() - t0)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("role", choices=["sim", "ctrl", "both"])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=float, default=2.0)
    ap.add_argument("--lockstep", action="store_true",
                    help="sim: step on each answer, not at deadlines; print steps/s")
    args = ap.parse_args()
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    node = rclpy.create_node(f"bare_{args.role}")
    ex = make_executor("events")
    ex.add_node(node)
    try:
        if args.role == "ctrl":
            ctrl = Ctrl(node)
            end = time.monotonic() + args.seconds + 120  # bounded even if sim never comes
            try:
                while not stop and time.monotonic() < end:
                    ex.spin_once(timeout_sec=0.1)
            finally:  # stopped by SIGTERM: the process's CPU per state answered
                print(f"{(time.process_time() - ctrl.cpu0) / max(ctrl.states, 1) * 1e6:.1f}",
                      flush=True)
            return 0
        if args.role == "both":
            Ctrl(node)
        sim = Sim(node)
        end = time.monotonic() + 30
        while sim.pub.get_subscription_count() == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        if args.lockstep:
            print(f"{lockstep_rate(ex, sim, args.warmup, args.seconds):.1f}")
            return 0
        spin_to_deadlines(ex, sim, args.warmup)
        sim.steps = sim.missed = sim.late = 0
        sim.latency.clear()
        cpu0 = time.process_time()
        spin_to_deadlines(ex, sim, args.seconds)
        cpu = (time.process_time() - cpu0) / max(sim.steps, 1) * 1e6
        lat = np.array(sim.latency) if sim.latency else np.array([np.nan])
        print(f"{sim.steps} {sim.missed + sim.late} {np.median(lat):.1f} "
              f"{np.percentile(lat, 99):.1f} {cpu:.1f}")
        return 0
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        return 0
    finally:
        close(ex, [node])


if __name__ == "__main__":
    sys.exit(main())
