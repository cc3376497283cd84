"""Throttled logging of repeated bad input, per kind of message. No rclpy: any logger with
``warning`` (rclpy's node logger, Python's logging) will do."""

from __future__ import annotations

import re
import time


class Throttle:
    """Log a repeated kind of bad input at most once per ``period`` s, each kind on its own.

    The kind is the message with its numbers removed, so "joint index 3" and "joint index 5"
    are one kind but "non-finite position" and "lacks joints" are two (rclpy's own throttle
    is per call site and would hide the second).
    """

    def __init__(self, logger, period: float = 1.0) -> None:
        self.logger = logger
        self.period = period
        self._last: dict[str, float] = {}
        self.suppressed = 0

    def warn(self, message: str) -> None:
        kind = re.sub(r"[-+0-9.e]+|\[.*?\]|'.*?'", "#", message)[:120]
        now = time.monotonic()
        if now - self._last.get(kind, -1e9) < self.period:
            self.suppressed += 1
            return
        if len(self._last) > 256:
            self._last.clear()
        self._last[kind] = now
        self.logger.warning(message)
