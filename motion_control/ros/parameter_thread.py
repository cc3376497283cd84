"""A node's parameter services on a thread of their own, so the loop's thread never blocks on
a parameter change's verdict.

rclpy answers ``<node>/set_parameters`` with the verdict of the node's on-set-parameters
callback, synchronously, on the thread that serves the service. A law switch's verdict is a
build and a stability check, ~1 ms in-process and several live: served on the loop's thread it
held the loop that long (the longest answer after a switch 4.1–5.1 ms in the median,
bench/bench_switch_latency.py). Here the services
that ``ros2 param`` calls (``<node>/set_parameters`` ... ``/list_parameters``) are served from
a hidden helper node (``_<node>_parameters``, in the node's namespace, which ``ros2 node list
--all`` shows) spun by an executor of its own on a thread of its own. Its callbacks are rclpy's
own ``ParameterService`` callbacks, bound to the real node, so the node's callback runs on this
thread: the controller hands the work to its loop thread, which does it in steps in the slack
of its periods, and waits for the verdict (ControllerNode._on_set_parameters).

The work is not done on this thread: Python runs one thread at a time, and a second thread
building the law delayed the loop thread's every wake-up (measured with a 0.5 ms sleep beside
a thread running the build: 0.42 ms late in the median, 1.6 ms at p99, 4.4 ms at worst, with
a switch interval of 0.1 ms; 27 ms in the median with Python's default 5 ms), and the
misses around a switch did not go down (bench_switch_latency.py, 3 runs each way). What this
thread does itself is rclpy's work around the verdict (~1–2 ms of CPU per request, measured),
and that still delays the loop thread: the longest answer after a switch is 2.7–3.2 ms in the
median (1.2–1.6 ms in quiet windows of the same runs).
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import weakref
from collections.abc import Callable, Generator
from contextlib import suppress

from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    GetParameterTypes,
    ListParameters,
    SetParameters,
    SetParametersAtomically,
)
from rclpy.executors import ExternalShutdownException, ShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.qos import qos_profile_parameters

from motion_control.core.controller import ParameterChange
from motion_control.core.errors import MotionControlError

#: s: the longest the parameter thread's Python (rclpy's work around a verdict, ~1–2 ms of CPU
#: per request) keeps the interpreter from the loop thread once a state has come for it
#: (sys.setswitchinterval, for the process; Python's default is 5 ms, five periods at 1 kHz).
#: Only threads that both run Python pay for it; the loop thread runs alone between requests.
SWITCH_INTERVAL = 1e-4
#: the thread's name as the system shows it (prctl PR_SET_NAME: at most 15 bytes)
THREAD_NAME = b"parameters"
PR_SET_NAME = 15


class ParameterThread:
    """``node``'s parameter services, served on a thread of their own (``thread``). The node
    is created with ``start_parameter_services=False``; ``close()`` stops the thread."""

    def __init__(self, node: Node) -> None:
        self.host = Node(f"_{node.get_name()}_parameters", namespace=node.get_namespace(),
                         context=node.context, use_global_arguments=False,
                         start_parameter_services=False, enable_rosout=False,
                         parameter_overrides=[Parameter("start_type_description_service",
                                                        value=False)])
        # rclpy's callbacks (rclpy.parameter_service), on the real node: what ros2 param sees
        # is what rclpy's own services answer
        service = ParameterService.__new__(ParameterService)
        service._node_weak_ref = weakref.ref(node)
        base = node.get_fully_qualified_name()
        for srv_type, name, callback in (
                (DescribeParameters, "describe_parameters",
                 service._describe_parameters_callback),
                (GetParameters, "get_parameters", service._get_parameters_callback),
                (GetParameterTypes, "get_parameter_types",
                 service._get_parameter_types_callback),
                (ListParameters, "list_parameters", service._list_parameters_callback),
                (SetParameters, "set_parameters", service._set_parameters_callback),
                (SetParametersAtomically, "set_parameters_atomically",
                 service._set_parameters_atomically_callback)):
            self.host.create_service(srv_type, f"{base}/{name}", callback,
                                     qos_profile=qos_profile_parameters)
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(self.host)
        self.thread = threading.Thread(target=self._spin, name=f"{node.get_name()} parameters",
                                       daemon=True)
        self._ready = threading.Event()
        sys.setswitchinterval(SWITCH_INTERVAL)
        self.thread.start()
        self._ready.wait(5.0)  # named and scheduled as it will be, before the node goes on

    def __repr__(self) -> str:
        return f"ParameterThread({self.host.get_fully_qualified_name()}, " \
               f"{'alive' if self.thread.is_alive() else 'stopped'})"

    def is_current(self) -> bool:
        """True on the parameter thread."""
        return threading.current_thread() is self.thread

    def _spin(self) -> None:
        with suppress(AttributeError, OSError):  # named for top -H and /proc/<pid>/task/*/comm
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_NAME, THREAD_NAME, 0, 0, 0)
        with suppress(AttributeError, OSError):  # not realtime, whatever the loop thread is
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        self._ready.set()
        with suppress(ExternalShutdownException, ShutdownException):
            self.executor.spin()

    def close(self, timeout: float = 2.0) -> None:
        """Stop serving: the executor, the thread (joined, at most ``timeout`` s), the host."""
        self.executor.shutdown(timeout_sec=timeout)
        self.thread.join(timeout)
        self.host.destroy_node()


class HandedChange:
    """A set of parameter changes the parameter thread handed to the loop thread: the steps of
    its validation (ControllerCore.accept_steps), then its verdict, which the parameter thread
    waits for (``wait``); the loop thread runs the steps (``step``)."""

    def __init__(self, steps: Generator[None, None, ParameterChange]) -> None:
        self.steps = steps
        self.result: ParameterChange | str | None = None  # the change applied, or the reason
        self._done = threading.Event()
        self._lock = threading.Lock()  # a step against a cancel: one or the other
        self._cancelled = False

    def __repr__(self) -> str:
        state = ("cancelled" if self._cancelled else "pending" if self.result is None else
                 "applied" if isinstance(self.result, ParameterChange) else "refused")
        return f"HandedChange({state})"

    def step(self, apply: Callable[[ParameterChange], None]) -> bool:
        """Run one step (on the loop thread); at the last, ``apply`` the change. True when it
        is over: applied, refused or cancelled."""
        with self._lock:
            if self._cancelled or self.result is not None:
                return True
            try:
                next(self.steps)
                return False
            except StopIteration as done:
                apply(done.value)
                self.result = done.value
            except MotionControlError as exc:
                self.result = str(exc)
            except Exception as exc:  # noqa: BLE001 - a bug refuses the change, never wedges
                self.result = f"the change failed: {type(exc).__name__}: {exc}; nothing applied"
            self._done.set()
            return True

    def wait(self, timeout: float) -> ParameterChange | str | None:
        """The verdict (the change applied, or the reason it was refused); None when the loop
        did not finish within ``timeout`` s, and then it never will (cancelled)."""
        if not self._done.wait(timeout):
            self.cancel()
        return self.result

    def cancel(self) -> None:
        """Never apply it, unless it already was."""
        with self._lock:
            if self.result is None:
                self._cancelled = True
        self._done.set()
