"""~/follow_joint_trajectory (control_msgs/action/FollowJointTrajectory) and ~/controller_state
(control_msgs/msg/JointTrajectoryControllerState), as joint_trajectory_controller offers them.
Wiring only: ControllerCore.on_goal, cancel_goal and its GoalMonitor decide (core/follow.py).

A goal is accepted at once and judged by the core: refused goals end aborted with the reason
in ``error_string`` and JTC's error_code (INVALID_GOAL, INVALID_JOINTS, OLD_HEADER_TIMESTAMP),
so a client always learns why. The goal's end arrives at a state callback; the execute
coroutine waits on a Future for it, so nothing blocks the executor.
"""

from __future__ import annotations

from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTrajectoryControllerState
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from trajectory_msgs.msg import JointTrajectoryPoint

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
        self._ends: dict[bytes, Future] = {}  # goal id -> its Outcome, once known
        core.on_goal_end = self._on_end
        self._server = ActionServer(
            node, FollowJointTrajectory, "~/follow_joint_trajectory",
            execute_callback=self._execute, goal_callback=lambda goal: GoalResponse.ACCEPT,
            handle_accepted_callback=self._on_accepted, cancel_callback=self._on_cancel)
        self._state_pub = node.create_publisher(JointTrajectoryControllerState,
                                                "~/controller_state", 10)
        self._state = JointTrajectoryControllerState(joint_names=core.joint_names,
                                                     speed_scaling_factor=1.0)
        self._feedback = FollowJointTrajectory.Feedback(joint_names=core.joint_names)
        node.create_timer(1.0 / monitor_rate, self._publish_feedback,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def __repr__(self) -> str:
        return (f"FollowJointTrajectoryServer({self.node.get_fully_qualified_name()}/"
                f"follow_joint_trajectory, {'a goal active' if self._active else 'idle'})")

    # -------------------------------------------------------------------- goals
    def _on_accepted(self, handle: ServerGoalHandle) -> None:
        key = bytes(handle.goal_id.uuid)
        self._ends[key] = Future()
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
            self._ends[key].set_result(Outcome("aborted", *refused))
        else:  # on_goal ended the goal this one preempts (_on_end) before it returned
            self._active = handle
        handle.execute()

    def _on_end(self, outcome: Outcome) -> None:
        """The core ended the active goal (success, abort, preemption, cancel)."""
        handle, self._active = self._active, None
        if handle is not None:
            self._ends[bytes(handle.goal_id.uuid)].set_result(outcome)

    def _on_cancel(self, handle: ServerGoalHandle) -> CancelResponse:
        if handle is self._active:
            self.core.cancel_goal()  # holds where the arm is; _on_end completes the goal
        return CancelResponse.ACCEPT

    async def _execute(self, handle: ServerGoalHandle) -> FollowJointTrajectory.Result:
        key = bytes(handle.goal_id.uuid)
        end = self._ends[key]
        if not end.done():
            await end
        del self._ends[key]
        outcome: Outcome = end.result()
        if outcome.status == "succeeded":
            handle.succeed()
        elif outcome.status == "canceled" and handle.is_cancel_requested:
            handle.canceled()
        else:
            handle.abort()
        return FollowJointTrajectory.Result(error_code=outcome.code, error_string=outcome.text)

    def _publish_feedback(self) -> None:
        core = self.core
        if self._active is None or core.goal is None:
            return
        f, o = self._feedback, core.out
        f.header.stamp = sec_to_stamp(core.t_last)
        f.desired = JointTrajectoryPoint(positions=core.q_d[o].tolist(),
                                         velocities=core.v_d[o].tolist(),
                                         accelerations=core.a_d[o].tolist())
        f.actual = JointTrajectoryPoint(positions=core.q[o].tolist(),
                                        velocities=core.v[o].tolist())
        f.error = JointTrajectoryPoint(positions=(core.q_d - core.q)[o].tolist(),
                                       velocities=(core.v_d - core.v)[o].tolist())
        self._active.publish_feedback(f)

    # -------------------------------------------------------------------- ~/controller_state
    def publish_state(self, stamp) -> None:
        """~/controller_state at a joint law's state (reference, feedback, error and output,
        in the ``joints`` order); called at the monitor rate."""
        core, s = self.core, self._state
        o = core.out
        s.header.stamp = stamp
        s.reference = JointTrajectoryPoint(positions=core.q_d[o].tolist(),
                                           velocities=core.v_d[o].tolist(),
                                           accelerations=core.a_d[o].tolist())
        s.feedback = JointTrajectoryPoint(positions=core.q[o].tolist(),
                                          velocities=core.v[o].tolist())
        s.error = JointTrajectoryPoint(positions=(core.q_d - core.q)[o].tolist(),
                                       velocities=(core.v_d - core.v)[o].tolist())
        s.output = JointTrajectoryPoint(effort=core.tau[o].tolist())
        self._state_pub.publish(s)

    def destroy(self) -> None:
        self._server.destroy()
