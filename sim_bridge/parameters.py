"""Every parameter of the sim_bridge node, declared once (see motion_control.core.parameters):
the node declares its descriptors from this table and checks values with it. No rclpy."""

from __future__ import annotations

from motion_control.core.parameters import SCHEDULING, Param

_PER_JOINT = "one value for all joints or one per joint"

SIM: tuple[Param, ...] = (
    Param("robot_description", "string", "",
          "URDF text of the arm, first in precedence as in the controller (meshes not found "
          "here are left out: the dynamics come from the inertias)", read_only=True),
    Param("robot", "string", "iiwa", "a built-in arm (iiwa, panda, xarm6, pendulum)",
          read_only=True),
    Param("urdf_path", "string", "", "a URDF file, used when robot_description is empty",
          read_only=True),
    Param("joints", "strings", [],
          "torque-controlled joints in command order; empty: the robot's arm joints (the "
          "URDF's movable ones); others are held by position control", read_only=True),
    Param("mode", "string", "lockstep",
          "lockstep: step when the answer to the last state arrives (deterministic); "
          "realtime: step at absolute wall-clock deadlines on the executor's thread, the last "
          "command held",
          choices=("lockstep", "realtime"), read_only=True),
    Param("time_step", "double", 0.001, "the pybullet step", "s", low=0.0, low_open=True,
          read_only=True),
    Param("command_timeout", "double", 0.1,
          "realtime: zero torque after this long without a command", "s", low=0.0,
          low_open=True, read_only=True),
    Param("lockstep_timeout", "double", 2.0,
          "lockstep: without an answer for this long, warn and offer the state again (it "
          "never steps without one)", "s", low=0.0, low_open=True, read_only=True),
    Param("publish_clock", "bool", True, "publish /clock (sim time)", read_only=True),
    Param("clock_every", "int", 10,
          "publish /clock on every N-th step (10: 100 Hz at the 1 ms step; 1: every step, "
          "which costs each reader, every node with use_sim_time, a message per step); "
          "/joint_states carries every step's time in its stamp", low=1, read_only=True),
    Param("wait_for_subscribers", "int", 0,
          "lockstep: no step until this many readers listen to /joint_states", low=0,
          read_only=True),
    Param("initial_positions", "doubles", 0.0,
          f"the joints' start, {_PER_JOINT}; 0 alone: zeros", "rad", read_only=True),
    Param("viscous_friction", "doubles", 0.0, f"τ_f = −b q̇, {_PER_JOINT}", "N·m·s/rad",
          low=0.0, read_only=True),
    Param("coulomb_friction", "doubles", 0.0, f"τ_f = −f_c sign(q̇), {_PER_JOINT}", "N·m",
          low=0.0, read_only=True),
    Param("disturbance", "doubles", 0.0, f"a constant torque added to every command, "
          f"{_PER_JOINT}", "N·m", read_only=True),
    Param("payload_mass", "double", 0.0, "a mass added at payload_link's centre of mass", "kg",
          low=0.0, read_only=True),
    Param("payload_link", "string", "", "the link of payload_mass; empty: the last link",
          read_only=True),
    Param("effort_limit", "doubles", 0.0,
          f"the actuators' limit, {_PER_JOINT}; 0 alone: the URDF's, .inf: none", "N·m",
          low=0.0, allow_inf=True, read_only=True),
    Param("position_noise", "double", 0.0, "σ of Gaussian noise on the measured q", "rad",
          low=0.0, read_only=True),
    Param("velocity_noise", "double", 0.0, "σ of Gaussian noise on the measured q̇", "rad/s",
          low=0.0, read_only=True),
    Param("seed", "int", 0, "the noise generator's seed", read_only=True),
    Param("executor", "string", "events",
          "the rclpy executor, read from the command line before the node exists",
          choices=("events", "single"), read_only=True),
    *SCHEDULING,
)
