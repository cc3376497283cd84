"""The controller's own recording (``record_bag``): the package's default topics, written from
inside the controller's process into a bag of ``record``'s layout.

Why: a ``record`` process is one more reliable reader of ``/joint_states`` and the commands,
and the middleware wakes its receive thread for every message, on the writers' path. On this
machine class that alone took a lockstep loop to 0.73-0.77 of its rate, with the reader doing
nothing at all (README, Benchmarks). Here the step path hands over the CDR bytes it already
holds: each state the controller takes, each command, resend and safe command it publishes,
and each monitor sample (``~/reference``, ``~/error``, the task topics) it writes, one
``deque.append`` on the loop thread. A thread of this class takes the queue every
``TAKE_PERIOD`` and writes it (``BagWriter``; zstd compresses without the GIL). The other
default topics (trajectories, targets, ``/diagnostics``, ``/parameter_events``: a few messages
a second) are taken as ``record`` takes them, by a ``Recorder`` on a node of this process that
nothing spins; it is in the controller's participant, so no participant is added either.

What differs from a ``record`` bag of the same run, and why:
- ``/joint_states`` holds the states the controller took (a state its reader's queue of 10
  dropped before the callback, a controller far behind, is not in the bag); in lockstep that
  is every state.
- For the step-path topics the log time and the publish time are both the wall clock when
  the controller took or published the message (the EventsExecutor's callback does not carry
  the publisher's source timestamp).
"""

from __future__ import annotations

import shutil
import threading
import time
from collections import deque
from collections.abc import Mapping
from pathlib import Path

import rclpy
from rclpy.parameter import Parameter

from motion_control.bag.writer import BagWriter
from motion_control.cli.record import Recorder, offered_qos
from motion_control.core.errors import SettingsError

#: s between two takes of the queue (a 1 kHz loop queues ~2 messages a ms; a take is a list
#: of batches, one per topic)
TAKE_PERIOD = 0.05
#: s between two looks at the graph for the other topics' publishers (as ``record``)
DISCOVERY_PERIOD = 0.5


class ControllerBag:
    """``ControllerBag(node, path, tapped, others, log)``: a bag at ``path`` (a folder that
    must not exist, in a writable place, relative to the process's working folder; else
    SettingsError naming what to change, and nothing is created). ``add(topic, data)`` queues
    one message of a ``tapped`` topic (name -> type) as its CDR bytes; ``others`` (names) are
    subscribed on a node of their own in ``node``'s context; ``log`` (info, error) says what
    happens. ``close()`` writes what is queued and finishes the bag; ``discard()`` also
    removes it (a change refused after the bag was opened)."""

    def __init__(self, node, path: str, tapped: Mapping[str, str], others: list[str],
                 log) -> None:
        self.path = Path(path).expanduser().absolute()  # as the logs name it
        self._node = node
        self._types = dict(tapped)
        self._log = log  # info and error (the node's)
        if not str(path).strip():
            raise SettingsError("record_bag must name a folder for the bag ('' records nothing)")
        try:
            self.writer = BagWriter(self.path, custom_data={
                "recorded_by": node.get_fully_qualified_name()})
        except FileExistsError:
            raise SettingsError(f"record_bag: {self.path} already exists; name a folder that "
                                f"does not (the bag is written into a new folder)") from None
        except OSError as exc:
            raise SettingsError(f"record_bag: cannot create {self.path} "
                                f"({exc.strerror or exc}); name a folder in a writable place"
                                ) from None
        self._queue: deque[tuple[str, bytes, int]] = deque()
        self.add = self._add  # bound once: the step path calls it per message
        self.failed = ""  # why writing stopped (a full disk, ...); '' while it works
        self._others_node = rclpy.create_node(
            f"{node.get_name()}_bag", namespace=node.get_namespace(), context=node.context,
            start_parameter_services=False, enable_rosout=False,
            parameter_overrides=[Parameter("start_type_description_service", value=False)])
        self._others = Recorder(self._others_node, self.writer, list(others), say=log.info)
        # subscribed now: the parameter event of the change that starts this bag is in it
        self._others.discover()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="record_bag", daemon=True)
        self._thread.start()

    def __repr__(self) -> str:
        return (f"ControllerBag({str(self.path)!r}, {self.writer.message_count} messages "
                f"written, {len(self._queue)} queued{', failed' if self.failed else ''})")

    def _add(self, topic: str, data: bytes) -> None:
        """Queue one message of a tapped topic, stamped now (wall clock, ns)."""
        self._queue.append((topic, data, time.time_ns()))

    def _run(self) -> None:
        next_discovery = time.monotonic() + DISCOVERY_PERIOD
        while True:
            stopping = self._stop.wait(TAKE_PERIOD)
            if not self.failed:
                try:
                    now = time.monotonic()
                    if now >= next_discovery:
                        self._others.discover()
                        next_discovery = now + DISCOVERY_PERIOD
                    self._write_queued()
                    self._others.take()
                except Exception as exc:  # noqa: BLE001 - say it once, stop writing, run on
                    self.failed = f"{type(exc).__name__}: {exc}"
                    self._queue.clear()
                    self.add = _drop
                    self._log.error(f"record_bag {self.path}: writing failed ({self.failed}); "
                                    f"recording stopped, the control loop runs on")
            if stopping:
                return

    def _write_queued(self) -> None:
        """Write what the queue holds, one batch per topic in the order queued."""
        q = self._queue
        batches: dict[str, list[tuple[bytes, int, int]]] = {}
        for _ in range(len(q)):  # popleft: the loop thread appends meanwhile
            topic, data, t = q.popleft()
            batch = batches.get(topic)
            if batch is None:
                batch = batches[topic] = []
            batch.append((data, t, t))
        for topic, batch in batches.items():
            if topic not in self.writer.topics:  # at its first message: the publishers known
                self.writer.add_topic(topic, self._types[topic],
                                      *offered_qos(self._node, topic))
                self._log.info(f"{topic}: recording into {self.path}")
            self.writer.write_batch(topic, batch)

    def close(self) -> None:
        """Write what is queued, finish the bag (summary, metadata.yaml) and drop the node of
        the other topics. Idempotent. The caller must have stopped handing messages over (the
        node swaps its bag under a lock first): what comes after this is dropped."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join()
        try:
            if not self.failed:
                self._write_queued()
                self._others.take()
            self.add = _drop
            self.writer.close()
        except Exception as exc:  # noqa: BLE001 - the node must stop all the same
            self._log.error(f"record_bag {self.path}: finishing the bag failed: {exc}")
        self._others_node.destroy_node()

    def discard(self) -> None:
        """``close()`` and remove the bag's folder."""
        self.close()
        shutil.rmtree(self.path, ignore_errors=True)


def _drop(topic: str, data: bytes) -> None:
    """``add`` once the bag is closed or failed: nothing is queued."""
