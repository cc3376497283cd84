"""The simulator's behaviour without ROS: which URDF to load, and the lockstep / realtime
protocol around a pybullet World. The node (sim_bridge.node) publishes what this decides.

``lockstep``: state k is offered; the command answering it (its label names state k) steps
the world and offers k + 1. The first command of a run does not step: state 0 is offered once
more, so the controller that answered sees the same state twice and knows the plant waits for
it, and the answer to that re-offer (the same command) takes the first step. The controller
watchdog's ``safe_command`` never steps it: the state is offered again. Without any answer the
state is re-offered, never stepped past.
``realtime``: a thread steps at absolute deadlines with the last command held, zero torque
after ``command_timeout``, the joints braked until the first command.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from motion_control.core import parameters
from motion_control.core.controller import ANSWER_LABEL, SAFE_LABEL
from motion_control.core.metrics import Window, window_figures
from motion_control.core.robots import BUILTIN_ROBOTS, builtin_urdf_path, resolve_urdf_path
from motion_control.core.throttle import Throttle
from sim_bridge.parameters import SIM
from sim_bridge.world import CommandError, World, WorldConfig, loadable_urdf

STARTUP_REOFFER = 0.5  # s: lockstep, until a first command, the state is offered this often


def _effort_limit(value):
    """The sim's actuator limit: 0 (the default) the URDF's, inf none, else the values."""
    if np.size(value) == 1:
        x = float(np.ravel(value)[0])
        if x == 0:
            return "urdf"
        if x == np.inf:
            return None
    return value


def load_world(values: Mapping[str, Any], log) -> tuple[World, str, Any]:
    """(world, what was loaded, a temporary directory to clean up or None) from the node's
    parameters: robot_description, else urdf_path, else the built-in ``robot``. ValueError
    naming the parameter to change."""
    v = {**parameters.defaults(SIM), **values}
    parameters.check_all(SIM, v)
    joints, tmp = list(v["joints"]), None
    if v["robot_description"].strip():  # the ROS convention, as the controller reads it
        try:
            text, missing = loadable_urdf(v["robot_description"])
        except Exception as exc:  # noqa: BLE001 - xml.etree's ParseError and friends
            raise ValueError(f"robot_description is not a URDF: {exc}") from None
        if missing:
            log.info(f"robot_description: {len(missing)} mesh file(s) not found here (e.g. "
                     f"{missing[0]}); simulated without that geometry, the dynamics come from "
                     f"the URDF's inertias")
        tmp = tempfile.TemporaryDirectory(prefix="sim_bridge_")
        urdf = str(Path(tmp.name) / "robot_description.urdf")
        Path(urdf).write_text(text)
        what = "robot_description"
    elif v["urdf_path"]:
        urdf = what = str(resolve_urdf_path(v["urdf_path"]))
    elif v["robot"] in BUILTIN_ROBOTS:
        urdf, what = str(builtin_urdf_path(v["robot"])), v["robot"]
        joints = joints or list(BUILTIN_ROBOTS[v["robot"]].joints)
    else:
        raise ValueError(f"unknown robot {v['robot']!r}; built-in robots are "
                         f"{sorted(BUILTIN_ROBOTS)} (or set urdf_path)")
    q0 = v["initial_positions"]
    try:
        world = World(WorldConfig(
            urdf_path=urdf, joints=joints, time_step=v["time_step"],
            initial_positions=[] if np.size(q0) == 1 and np.ravel(q0)[0] == 0 else q0,
            viscous_friction=v["viscous_friction"], coulomb_friction=v["coulomb_friction"],
            disturbance=v["disturbance"], payload_mass=v["payload_mass"],
            payload_link=v["payload_link"], effort_limit=_effort_limit(v["effort_limit"]),
            position_noise=v["position_noise"], velocity_noise=v["velocity_noise"],
            seed=v["seed"]))
    except Exception as exc:  # noqa: BLE001 - pybullet raises plain errors
        if tmp is not None:
            tmp.cleanup()
        raise ValueError(f"cannot simulate {what}: {exc}") from None
    for warning in world.warnings():  # once per world, in words, through the node's logger
        log.warning(f"{what}: {warning}")
    return world, what, tmp


class SimCore:
    """The protocol around ``world``. ``offer(reoffer)`` is the node's publish of the state
    (and /clock unless a re-offer), which calls ``offered(reoffer)`` back; ``subscribers()``
    counts /joint_states readers."""

    def __init__(self, world: World, values: Mapping[str, Any], log,
                 offer: Callable[[bool], None], subscribers: Callable[[], int],
                 clock: Callable[[], float] = time.perf_counter) -> None:
        v = {**parameters.defaults(SIM), **values}
        self.clock = clock  # the wall clock (s) of timeouts and latencies
        self.world = world
        self.log = log
        self._bad_input = Throttle(log, 1.0)
        self.mode = v["mode"]
        self.command_timeout = v["command_timeout"]
        self.lockstep_timeout = v["lockstep_timeout"]
        # lockstep: no step until this many readers listen to /joint_states (a recorder
        # attached before the run starts, as a paused simulator would wait)
        self.wait_for_subscribers = int(v["wait_for_subscribers"])
        self._offer, self._subscribers = offer, subscribers
        self.last_command: list[float] | None = None  # as World.check_command returns it
        self._last_cmd_wall = -np.inf
        self.awaiting_since: float | None = None
        self._timed_out = False
        self.rejected = 0
        self.reoffers = 0  # lockstep: states offered again (a watchdog's safe command, a timeout)
        self.late_answers = 0  # lockstep: answers to a state already stepped past, ignored
        self.late_steps = 0  # realtime: periods stepped late, caught up with the held command
        self.missed = 0  # realtime: steps taken before the answer to the previous state came
        self.zero_torque_spells = 0  # realtime: times no command came for command_timeout
        self.zero_torque_steps = 0  # realtime: periods stepped on zero torque for that
        self.steps_published = 0
        self._t_state_wall = 0.0
        self._answered = True
        self._shown_twice = False  # lockstep: the first answer re-offers state 0 (``start``)
        self.latency_us = Window(20000)

    def __repr__(self) -> str:
        return f"SimCore({self.mode}, t = {self.world.time:.3f} s, {self.world.steps} steps)"

    def offered(self, reoffer: bool) -> None:
        """The node has just published the state: latency and answers count from a first
        offer, not from a re-offer of the same state."""
        self.awaiting_since = self.clock()
        if not reoffer:
            self._t_state_wall = self.awaiting_since
            self._answered = False
            self.steps_published += 1

    @property
    def awaiting_answer(self) -> bool:
        """The state offered has no answer yet from a controller that is answering (a command
        came within command_timeout): the answer may still come in this period."""
        return (not self._answered and self.last_command is not None
                and self.clock() - self._last_cmd_wall <= self.command_timeout)

    def start(self) -> None:
        """The first offer. In lockstep the first answer re-offers it (``on_command``): the
        controller that answered sees the state twice before the plant moves. (A duplicate sent
        at once could reach a reader that matched between the two copies as one state.)"""
        self._offer(False)

    def on_command(self, label: str, data) -> None:
        """A command (its layout label, its torques in ``joints`` order)."""
        if self.mode == "lockstep":
            if label == SAFE_LABEL:
                # the controller's watchdog: it has not seen our state. The plant waits (it is
                # paused, not moving): offer the state again instead of stepping on zero torque.
                if self.awaiting_since is not None:
                    self.reoffers += 1
                    self._offer(True)
                return
            if label.startswith(ANSWER_LABEL) and label[len(ANSWER_LABEL):] != str(
                    self.world.time_ns):
                self.late_answers += 1  # answers a state already stepped past: not ours now
                return
        try:
            tau = self.world.check_command(data)
        except CommandError as exc:
            self.refuse(str(exc))
            return
        if self.mode == "lockstep" and self.wait_for_subscribers and \
                self._subscribers() < self.wait_for_subscribers:
            return  # still waiting for listeners: state 0 is offered again by the timer
        self.wait_for_subscribers = 0
        self.last_command = tau
        self._last_cmd_wall = self.clock()
        if not self._answered:
            self._answered = True
            self.latency_us.append((self._last_cmd_wall - self._t_state_wall) * 1e6)
        if self.mode == "lockstep" and self.awaiting_since is not None:
            self.awaiting_since = None
            if self._timed_out:
                self._timed_out = False
                self.log.info("commands are back: lockstep resumes")
            if not self._shown_twice:  # this controller has seen state 0 once: show it again
                self._shown_twice = True
                self._offer(True)
                return
            self.world.step_checked(tau)
            self._offer(False)

    def refuse(self, reason: str) -> None:
        """A command that could not be read at all (``reason`` says why): counted and logged
        (throttled) as a rejected command; nothing applied."""
        self.rejected += 1
        self._bad_input.warn(f"command rejected, not applied: {reason}")

    def check_lockstep(self) -> None:
        """Lockstep timer: no answer for a while → offer the state again (never step)."""
        since = self.awaiting_since
        started = self.world.steps > 0  # past the handshake: a controller went quiet
        wait = self.lockstep_timeout if started else STARTUP_REOFFER
        if since is None or self.clock() - since < wait:
            return
        if started and not self._timed_out:
            self._timed_out = True
            self.log.warning(f"no command within lockstep_timeout = {self.lockstep_timeout} s: "
                             f"paused, offering the state again until a controller answers")
        self.reoffers += 1
        # never answered: a fresh offer (latency counts from it), as the first
        self._offer(self.last_command is not None)

    def tick_realtime(self) -> None:
        """One period: the last command held (zero after command_timeout), one step, state."""
        now = self.clock()
        if not self._answered and self.last_command is not None:
            self.missed += 1
        if now - self._last_cmd_wall <= self.command_timeout:
            if self._timed_out:
                self._timed_out = False
                self.log.info("commands are back")
            self.world.step_checked(self.last_command)
        elif self.last_command is None:
            self.world.idle_step()  # brakes on until the first command arrives
        else:
            if not self._timed_out:
                self._timed_out = True
                self.zero_torque_spells += 1
                self.log.warning(f"no command for {self.command_timeout} s: zero torque")
            self.zero_torque_steps += 1
            self.world.step_checked([0.0] * self.world.n)
        self._offer(False)

    def diagnostics(self) -> dict[str, str]:
        """The simulator's health: steps, rejected commands, realtime misses and latency."""
        median, p99, _ = window_figures(self.latency_us, (50.0, 99.0))
        return {"mode": self.mode, "sim_time": f"{self.world.time:.3f}",
                "steps": str(self.world.steps), "commands_rejected": str(self.rejected),
                "reoffers": str(self.reoffers), "late_answers": str(self.late_answers),
                "missed_periods": str(self.missed), "late_steps": str(self.late_steps),
                "zero_torque_spells": str(self.zero_torque_spells),
                "zero_torque_steps": str(self.zero_torque_steps),
                "latency_us_median": f"{median:.1f}", "latency_us_p99": f"{p99:.1f}"}
