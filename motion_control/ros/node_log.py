"""A node's logger at the cost of one rcutils call.

rclpy's ``RcutilsLogger.log`` finds its caller with ``inspect.getframeinfo`` (which reads the
caller's source line) and resolves file paths with ``os.path.realpath`` at every call: measured
on this machine class, 0.64–0.70 ms per message, of which the rcutils call that prints it and
writes ``/rosout`` is 9 µs. On the loop thread that is most of a 1 ms period for every message
(a refused law switch, a throttled bad-input warning); on the parameter thread it holds the
interpreter from the loop thread (after every law switch's INFO).

``NodeLog`` makes the same rcutils call with the same arguments (the logger's name, the
severity, the caller's function, file and line) and the same severity check, so the console
line and the ``/rosout`` message are what rclpy's logger gives. It does not take rclpy's
filter keywords (``throttle_duration_sec``, ``once``, ``skip_first``): this package throttles
with ``motion_control.core.throttle``.
"""

from __future__ import annotations

import sys

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity


class NodeLog:
    """``logger`` (a node's ``get_logger()``) with ``debug`` … ``fatal`` at rcutils' cost."""

    def __init__(self, logger) -> None:
        self.name: str = logger.name

    def __repr__(self) -> str:
        return f"NodeLog({self.name!r})"

    def _log(self, severity: LoggingSeverity, message: str) -> bool:
        if not _rclpy.rclpy_logging_logger_is_enabled_for(self.name, severity):
            return False
        caller = sys._getframe(2)  # the code that called debug() ... fatal()
        code = caller.f_code
        _rclpy.rclpy_logging_rcutils_log(severity, self.name, str(message), code.co_name,
                                         code.co_filename, caller.f_lineno)
        return True

    def debug(self, message: str) -> bool:
        return self._log(LoggingSeverity.DEBUG, message)

    def info(self, message: str) -> bool:
        return self._log(LoggingSeverity.INFO, message)

    def warning(self, message: str) -> bool:
        return self._log(LoggingSeverity.WARN, message)

    warn = warning

    def error(self, message: str) -> bool:
        return self._log(LoggingSeverity.ERROR, message)

    def fatal(self, message: str) -> bool:
        return self._log(LoggingSeverity.FATAL, message)
