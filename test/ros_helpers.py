"""Real processes and a real probe node over DDS, with bounded waits and guaranteed cleanup."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.node import Node

BIN = Path(sys.executable).parent
CONFIG = Path(__file__).resolve().parent.parent / "config"


def fresh_domain() -> int:
    """A DDS domain id for one test (100–199), so runs and tests never hear each other."""
    return random.Random(time.time_ns() ^ os.getpid()).randrange(100, 200)


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    return env


ALL: list[Proc] = []  # every process started, so a failed teardown still leaves none behind


def kill_all() -> None:
    """SIGKILL every process group this test session started and that is still alive."""
    for proc in ALL:
        if proc.alive():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.popen.pid, signal.SIGKILL)
            proc.popen.wait(5)
    ALL.clear()


class Proc:
    """A console script started with --ros-args; stop() ends it (SIGINT, then SIGKILL)."""

    def __init__(self, name: str, args: list[str], domain: int, log_dir: Path) -> None:
        self.name = name
        self.log = log_dir / f"{name}-{time.monotonic_ns()}.log"
        self._fh = open(self.log, "w")  # noqa: SIM115 - closed in stop()
        self.popen = subprocess.Popen([str(BIN / name), *args], env=ros_env(domain),
                                      stdout=self._fh, stderr=subprocess.STDOUT,
                                      start_new_session=True)
        ALL.append(self)

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text()

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.alive():
            self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        if not self._fh.closed:
            self._fh.close()
        return self.popen.returncode


class Probe:
    """An rclpy node in its own context and domain, spun only inside bounded waits."""

    def __init__(self, domain: int, name: str = "probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(end - time.monotonic(), 0.0)))

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until predicate() holds; AssertionError naming ``what`` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.05)
        if predicate():
            return
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def call(self, client, request, timeout: float = 10.0):
        """A service call with bounded waits for the server and the answer."""
        self.wait_for(client.service_is_ready, timeout, f"service {client.srv_name}")
        future = client.call_async(request)
        self.wait_for(future.done, timeout, f"answer of {client.srv_name}")
        return future.result()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
