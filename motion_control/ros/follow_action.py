"""~/follow_joint_trajectory (control_msgs/action/FollowJointTrajectory) and ~/controller_state
(control_msgs/msg/JointTrajectoryControllerState), as joint_trajectory_controller offers them.
Wiring only: ControllerCore.on_goal, cancel_goal and its GoalMonitor decide (core/follow.py).

A goal is accepted at once and judged by the core: refused goals end aborted with the reason
in ``error_string`` and JTC's error_code (INVALID_GOAL, INVALID_JOINTS, OLD_HEADER_TIMESTAMP),
so a client always learns why. An accepted goal is marked EXECUTING; its execute callback is
scheduled only once the core has ended it, and runs to completion at once. (An execute
coroutine awaiting the end would do: rclpy's EventsExecutor resumes a waiting coroutine
on every turn, and the controller then spun one core at 100 % for the whole goal.)
"""

from __future__ import annotations

import contextlib
import time

import numpy as np
from action_msgs.msg import GoalStatus
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTrajectoryControllerState
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from motion_control.core.controller import ControllerCore
from motion_control.core.follow import INVALID_GOAL, Outcome
from motion_control.ros.messages import sec_to_stamp, stamp_to_sec, trajectory_points


def _tolerances(entries) -> list[tuple[str, float, float, float]]:
    return [(t.name, t.position, t.velocity, t.acceleration) for t in entries]


class FollowJointTrajectoryServer:
    """The action server of one ControllerNode, and its ~/controller_state publisher."""

    def __init__(self, node: Node, core: ControllerCore, monitor_rate: float) -> None:
        self.node, self.core = node, core
        self._active: ServerGoalHandle | None = None
        self._ends: dict[bytes, Outcome] = {}  # goal id -> how it ended, until reported
        core.on_goal_end = self._on_end
        self._server = ActionServer(
            node, FollowJointTrajectory, "~/follow_joint_trajectory",
            execute_callback=self._finish, goal_callback=lambda goal: GoalResponse.ACCEPT,
            handle_accepted_callback=self._on_accepted, cancel_callback=self._on_cancel)
        self._state_pub = node.create_publisher(JointTrajectoryControllerState,
                                                "~/controller_state", 10)
        self._state = JointTrajectoryControllerState(joint_names=core.joint_names,
                                                     speed_scaling_factor=1.0)
        self._feedback = FollowJointTrajectory.Feedback(joint_names=core.joint_names)
        self._feedback_period = 1.0 / monitor_rate
        self._next_feedback = 0.0  # time.perf_counter() at which the next one is due

    def __repr__(self) -> str:
        return (f"FollowJointTrajectoryServer({self.node.get_fully_qualified_name()}/"
                f"follow_joint_trajectory, {'a goal active' if self._active else 'idle'})")

    # -------------------------------------------------------------------- goals
    def _on_accepted(self, handle: ServerGoalHandle) -> None:
        goal = handle.request
        if goal.multi_dof_trajectory.points or goal.multi_dof_trajectory.joint_names:
            refused = (INVALID_GOAL, "multi_dof_trajectory is not supported: this controller "
                                     "drives single-DOF joints only")
            self.core.reject_trajectory(refused[1])
        else:
            traj = goal.trajectory
            refused = self.core.on_goal(
                traj.joint_names, trajectory_points(traj), stamp_to_sec(traj.header.stamp),
                _tolerances(goal.path_tolerance), _tolerances(goal.goal_tolerance),
                stamp_to_sec(goal.goal_time_tolerance))
        if refused is not None:  # nothing changed: an active goal goes on
            self._end(handle, Outcome("aborted", *refused))
            return
        # on_goal ended the goal this one preempts (_on_end) before it returned
        self._active = handle
        # EXECUTING now, as JTC's goals are; the execute callback runs at the end (another
        # rclpy without this: the goal shows ACCEPTED until its end)
        with contextlib.suppress(Exception):
            handle._update_state(_rclpy.GoalEvent.EXECUTE)

    def _on_end(self, outcome: Outcome) -> None:
        """The core ended the active goal (success, abort, preemption, cancel)."""
        handle, self._active = self._active, None
        if handle is not None:
            self._end(handle, outcome)

    def _end(self, handle: ServerGoalHandle, outcome: Outcome) -> None:
        """Schedule the goal's execute callback (_finish), which reports ``outcome``."""
        self._ends[bytes(handle.goal_id.uuid)] = outcome
        if handle.status == GoalStatus.STATUS_ACCEPTED:  # refused, or an rclpy without it
            handle.execute(self._finish)
        else:  # EXECUTING since acceptance (or CANCELING since): only the callback is due
            self._server.notify_execute(handle, self._finish)

    def _on_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        if handle is self._active:
            self.core.cancel_goal()  # holds where the arm is; _on_end completes the goal
        return CancelResponse.ACCEPT

    def _finish(self, handle: ServerGoalHandle) -> FollowJointTrajectory.Result:
        """The execute callback, run once the goal has ended: its state and result."""
        outcome = self._ends.pop(bytes(handle.goal_id.uuid))
        if outcome.status == "succeeded":
            handle.succeed()
        elif outcome.status == "canceled" and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return FollowJointTrajectory.Result(error_code=outcome.code, error_string=outcome.text)

    def after_command(self) -> None:
        """Deferred work after a command while a goal is active (the node's DeferredWork):
        the goal's feedback, when due (every 1/action_monitor_rate s of wall clock). Sent after
        the command, it never delays one; from a timer of its own it could run while a state
        waited for its answer (seen: the lockstep loop 6 % slower at 20 Hz)."""
        if self._active is None:  # set exactly while the core has a goal
            return
        now = time.perf_counter()
        if now < self._next_feedback:
            return
        self._next_feedback = max(self._next_feedback + self._feedback_period, now)
        core, o, f = self.core, self.core.out, self._feedback
        f.header.stamp = sec_to_stamp(core.t_last)
        f.desired.positions = core.q_d[o].tolist()
        f.desired.velocities = core.v_d[o].tolist()
        f.desired.accelerations = core.a_d[o].tolist()
        f.actual.positions = core.q[o].tolist()
        f.actual.velocities = core.v[o].tolist()
        f.error.positions = (core.q_d - core.q)[o].tolist()
        f.error.velocities = (core.v_d - core.v)[o].tolist()
        self._active.publish_feedback(f)

    # -------------------------------------------------------------------- ~/controller_state
    def state_readers(self) -> int:
        """How many readers ~/controller_state has."""
        return self._state_pub.get_subscription_count()

    def publish_state(self, reference: JointState, error: JointState, q: np.ndarray,
                      v: np.ndarray, a_d: np.ndarray) -> None:
        """~/controller_state at a joint law's state, from the ~/reference and ~/error just
        filled for it (q_d, q̇_d, τ; e, ė) and that state's q, q̇, q̈_d (n,), all in the
        ``joints`` order."""
        s = self._state
        s.header.stamp = reference.header.stamp
        s.reference.positions = reference.position
        s.reference.velocities = reference.velocity
        s.reference.accelerations = a_d.tolist()
        s.feedback.positions = q.tolist()
        s.feedback.velocities = v.tolist()
        s.error.positions = error.position
        s.error.velocities = error.velocity
        s.output.effort = reference.effort
        self._state_pub.publish(s)
