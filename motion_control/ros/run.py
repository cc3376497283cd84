"""Running rclpy nodes as good citizens: --ros-args honoured, clean exit on SIGINT/SIGTERM."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

SPIN_TIMEOUT = 0.1  # s. EventsExecutor here needs a timeout to hear other processes.


def make_executor(kind: str = "events"):
    """``events`` (rclpy.experimental.EventsExecutor: ~11 µs per callback) or ``single``."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == "single":
        return rclpy.executors.SingleThreadedExecutor()
    raise ValueError(f"executor must be 'events' or 'single', got {kind!r}")


def executor_choice(args: Sequence[str] | None) -> str:
    """The executor named by ``-p executor:=events|single`` on the command line (default
    events). It is read before rclpy.init because the executor must exist before the node."""
    argv = list(sys.argv if args is None else args)
    for a, b in zip(argv, argv[1:], strict=False):
        if a in ("-p", "--param") and b.startswith("executor:="):
            return b.split(":=", 1)[1]
    return "events"


def wait_for_subscribers(node: Node, publishers, timeout: float) -> bool:
    """Spin ``node`` until every publisher has a subscriber, at most ``timeout`` s."""
    end = time.monotonic() + timeout
    while not all(p.get_subscription_count() for p in publishers):
        if time.monotonic() > end:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def _shutting_down(grace: float = 0.5) -> bool:
    """True if rclpy is shut down now or within ``grace`` s (a signal being handled)."""
    end = time.monotonic() + grace
    while time.monotonic() < end:
        if not rclpy.ok():
            return True
        time.sleep(0.01)
    return not rclpy.ok()


def run(factories: Sequence[Callable[[], Node]], args: Sequence[str] | None = None,
        executor: str = "events") -> int:
    """Init rclpy with ``args`` (sys.argv: --ros-args), build nodes, spin until shut down."""
    rclpy.init(args=list(sys.argv if args is None else args))
    nodes: list[Node] = []
    code = 0
    ex = None
    try:
        ex = make_executor(executor)
        for f in factories:
            nodes.append(f())
            ex.add_node(nodes[-1])
        errors: list[float] = []
        while rclpy.ok():
            try:
                ex.spin_once(timeout_sec=SPIN_TIMEOUT)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:  # noqa: BLE001 - a callback failed: keep the node up
                if _shutting_down():
                    break  # the experimental EventsExecutor can raise while Ctrl-C stops it
                now = time.monotonic()
                errors = [t for t in errors if now - t < 1.0] + [now]
                nodes[-1].get_logger().error(f"callback failed: {type(exc).__name__}: {exc}")
                if len(errors) > 100:
                    raise RuntimeError(f"callbacks keep failing: {exc}") from exc
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - one clear line, no traceback
        name = nodes[-1].get_name() if nodes else "node"
        print(f"[{name}] fatal: {type(exc).__name__}: {exc}", file=sys.stderr)
        code = 1
    finally:
        close(ex, nodes)
    return code


def close(executor, nodes: Sequence[Node]) -> None:
    """Shut the executor down, then destroy the nodes, then rclpy.

    Order matters: an EventsExecutor left to the garbage collector at interpreter exit can
    deadlock Fast DDS's participant teardown (seen: a sim hung after SIGTERM).
    """
    if executor is not None:
        for n in nodes:
            executor.remove_node(n)
        executor.shutdown(timeout_sec=1.0)
    for n in nodes:
        n.destroy_node()
    rclpy.try_shutdown()
