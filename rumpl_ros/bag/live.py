"""Bags on a live ROS 2 graph: play a bag's topics, record topics into a bag (rclpy).

This module and ``rumpl_ros.node`` are the only ones that import rclpy; the
rest of ``rumpl_ros.bag`` is ROS-free.

* :class:`BagPlayer` publishes the CDR bytes from the bag as they are
  (``Publisher.publish(bytes)``), paced by log time (the recorded rate) or
  ``rate`` times faster. A topic is played when rclpy can import its type (the
  first message is decoded once with ``rclpy.serialization.deserialize_message``
  to check the definitions agree); others are skipped with a warning (e.g.
  ``tf2_msgs`` is not on PyPI, so ``/tf_static`` is skipped without ROS).
  Latched topics (``/tf_static``) get a transient-local publisher.
* :class:`BagRecorder` subscribes with ``raw=True`` (serialized CDR) and writes
  the bytes unchanged with :class:`~rumpl_ros.bag.writer.StreamingBagWriter`, using the
  type's definition from the rosbags typestore; log time is the receive time.
  Topics that do not exist yet are picked up when they appear. The file is synced
  to the disk about every second, so a killed recording keeps all but its last
  second (:mod:`rumpl_ros.bag.recovery`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

from .errors import BagError
from .reader import BagReader
from .salvage import Salvage, readable_messages, salvage_report
from .writer import LATCHED, RELIABLE, StreamingBagWriter

__all__ = ["BagPlayer", "BagRecorder", "PlayedTopic", "spinning"]

log = logging.getLogger("rumpl.bag.live")

_LATCHED_TOPICS = ("/tf_static",)


class PlayedTopic(NamedTuple):
    """A topic the player publishes: name, type and message count."""

    name: str
    msgtype: str
    count: int


@contextmanager
def spinning(executor: Any) -> Iterator[threading.Thread]:
    """Spin ``executor`` in a background thread for the ``with`` block; shut it down and join on exit.

    Nodes must be destroyed only after the block (destroying them while the
    executor waits in another thread aborts the process).
    """
    thread = threading.Thread(target=executor.spin, name="rumpl-spin", daemon=True)
    thread.start()
    try:
        yield thread
    finally:
        executor.shutdown(timeout_sec=2.0)
        thread.join(timeout=2.0)


def _qos(latched: bool, depth: int) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if latched:
        return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


class BagPlayer:
    """Publish a bag's messages on ``node``.

    Args:
        node: the rclpy node that owns the publishers.
        path: bag folder or ``.mcap`` file.
        topics: play only these (default: every topic whose type rclpy can import).
        exclude: never play these.
        rate: speed factor (1 = recorded rate by log time; must be > 0).
        queue_depth: history depth of the publishers (reliable).
        skip_damaged: go on past damaged MCAP chunks and leave out messages whose bytes do
            not decode as their type (each message is decoded once while the bag loads);
            :attr:`salvage` says what was lost. Without it a damaged chunk is an error.

    Raises:
        BagError: unreadable bag, unknown topics, or nothing playable.
        DamagedBagError: a damaged MCAP chunk (without ``skip_damaged``).
    """

    def __init__(self, node: Any, path: str | Path, *, topics: Sequence[str] | None = None,
                 exclude: Iterable[str] = (), rate: float = 1.0, queue_depth: int = 100,
                 skip_damaged: bool = False) -> None:
        from rclpy.serialization import deserialize_message

        from msg_adapters import MessageTypeUnavailableError, RclpyTypes

        if not rate > 0:
            raise BagError(f"rate must be > 0, got {rate}")
        self.node, self.path, self.rate = node, Path(path), float(rate)
        factory = RclpyTypes()
        skip = set(exclude)
        self.publishers: dict[str, Any] = {}
        self.topics: list[PlayedTopic] = []
        self.skipped: dict[str, str] = {}
        self._messages: list[tuple[int, str, bytes]] = []
        #: With ``skip_damaged``: what was read and lost (:class:`~rumpl_ros.bag.salvage.Salvage`); else None.
        self.salvage: Salvage | None = None
        undecodable: list[str] = []
        with BagReader(self.path, skip_damaged=skip_damaged) as reader:
            available = reader.topics
            if topics is not None:
                missing = [t for t in topics if t not in available]
                if missing:
                    raise BagError(f"{self.path}: no topic(s) {', '.join(missing)} (it has: "
                                   f"{', '.join(available)})")
            wanted = [t for t in (topics if topics is not None else available) if t not in skip]
            classes = {}
            for name in wanted:
                msgtype = available[name].msgtype
                try:
                    classes[name] = factory.message_class(msgtype)
                except MessageTypeUnavailableError:
                    package = msgtype.split("/")[0]
                    hint = " (build it: msg_adapters.interface_build)" if package in ("yolo_msgs", "hri_msgs") else ""
                    self.skipped[name] = f"{msgtype} is not importable in rclpy{hint}"
            checked: set[str] = set()
            messages = (readable_messages(reader, undecodable, topics=list(classes)) if skip_damaged
                        else reader.messages(list(classes)))
            for message in messages:
                if message.topic not in checked:
                    checked.add(message.topic)
                    try:
                        deserialize_message(message.raw, classes[message.topic])
                    except Exception as exc:  # rclpy raises several types for bad CDR
                        self.skipped[message.topic] = f"its messages do not decode as the rclpy type ({exc})"
                if message.topic not in self.skipped:
                    self._messages.append((message.log_time_ns, message.topic, message.raw))
            if skip_damaged:
                self.salvage = salvage_report(reader, len(self._messages), undecodable)
        for name, reason in sorted(self.skipped.items()):
            log.warning("not playing %s: %s", name, reason)
        counts: dict[str, int] = {}
        for _t, name, _raw in self._messages:
            counts[name] = counts.get(name, 0) + 1
        for name in sorted(counts):
            self.publishers[name] = node.create_publisher(classes[name], name,
                                                          _qos(name in _LATCHED_TOPICS, queue_depth))
            self.topics.append(PlayedTopic(name, available[name].msgtype, counts[name]))
        if not self._messages:
            why = "; ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
            raise BagError(f"{self.path}: nothing to play" + (f" ({why})" if why else ""))
        self.published = 0

    @property
    def duration_s(self) -> float:
        """Playing time of one pass at ``rate``, seconds."""
        return (self._messages[-1][0] - self._messages[0][0]) / 1e9 / self.rate

    def wait_for_subscribers(self, topics: Iterable[str], timeout_s: float,
                             stop: threading.Event | None = None) -> list[str]:
        """Wait until each of ``topics`` has a subscriber (or ``stop`` is set); returns those still without one."""
        stop = stop or threading.Event()
        pending = [t for t in topics if t in self.publishers]
        deadline = time.monotonic() + timeout_s
        while True:
            pending = [t for t in pending if self.publishers[t].get_subscription_count() == 0]
            if not pending or time.monotonic() >= deadline or stop.wait(0.05):
                return pending

    def play(self, *, loop: bool = False, loops: int | None = None, stop: threading.Event | None = None,
             on_message: Callable[[str, int], None] | None = None) -> int:
        """Publish every message at its time (log time / rate after the start); returns how many were published.

        Each pass publishes the bag's bytes unchanged, so the stamps jump back at every new
        pass; the lifter detects that (``docs/sync.md``, time jumps).

        Args:
            loop: start again at the end until ``stop`` is set.
            loops: with ``loop``, stop after this many passes (None: until ``stop``).
            stop: ends playing when set (checked between messages).
            on_message: called with (topic, log time) after each publish.
        """
        if loops is not None and loops < 1:
            raise BagError(f"loops must be >= 1, got {loops}")
        stop = stop or threading.Event()
        first = self._messages[0][0]
        passes = 0
        while True:
            start = time.monotonic()
            for log_ns, topic, raw in self._messages:
                due = start + (log_ns - first) / 1e9 / self.rate
                while not stop.is_set():
                    wait = due - time.monotonic()
                    if wait <= 0:
                        break
                    stop.wait(min(wait, 0.1))
                if stop.is_set():
                    return self.published
                self.publishers[topic].publish(raw)
                self.published += 1
                if on_message is not None:
                    on_message(topic, log_ns)
            passes += 1
            if not loop or (loops is not None and passes >= loops):
                return self.published


class BagRecorder:
    """Record topics of the live graph into a bag (CDR bytes as received).

    Args:
        node: the rclpy node that owns the subscriptions.
        path: output ``.mcap`` file or bag folder.
        topics: topic names to record.
        typestore: rosbags typestore with the topics' types (default ``msg_adapters.make_typestore()``).
        overwrite: replace an existing bag.
        discovery_period_s: how often to look for topics that have not appeared yet.
        sync_period_s: how often the open chunk is closed and the file synced to the disk
            (what a kill or a power loss can lose).

    Call :meth:`close` to finish the file (also on Ctrl-C). Log times are the receive
    times, kept from going backwards (the file must be readable in file order when it
    was never finished).
    """

    def __init__(self, node: Any, path: str | Path, topics: Sequence[str], *, typestore: Any = None,
                 overwrite: bool = False, discovery_period_s: float = 0.2, sync_period_s: float = 1.0) -> None:
        from msg_adapters import make_typestore

        if not topics:
            raise BagError("no topics to record")
        self.node = node
        self.path = Path(path)
        self.wanted = [t if t.startswith("/") else f"/{t}" for t in topics]
        self.typestore = typestore if typestore is not None else make_typestore()
        self._writer = StreamingBagWriter(self.path, self.typestore, overwrite=overwrite)
        self._writer.open()
        self._lock = threading.Lock()
        self._last_ns = 0
        self._subs: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}
        self.counts: dict[str, int] = {}
        self._closed = False
        self._discover()
        self._timer = node.create_timer(discovery_period_s, self._discover)
        self._sync_timer = node.create_timer(sync_period_s, self.sync)

    def _discover(self) -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from msg_adapters import MessageTypeUnavailableError, RclpyTypes

        if self._closed or all(t in self._subs or t in self.skipped for t in self.wanted):
            return
        graph = dict(self.node.get_topic_names_and_types())
        factory = RclpyTypes()
        for topic in self.wanted:
            if topic in self._subs or topic in self.skipped or topic not in graph:
                continue
            msgtype = graph[topic][0]
            if msgtype not in self.typestore.types:
                self.skipped[topic] = f"{msgtype} is not in the rosbags typestore (no definition to store)"
                log.warning("not recording %s: %s", topic, self.skipped[topic])
                continue
            try:
                cls = factory.message_class(msgtype)
            except MessageTypeUnavailableError as exc:
                self.skipped[topic] = str(exc)
                log.warning("not recording %s: %s", topic, exc)
                continue
            latched = any(info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                          for info in self.node.get_publishers_info_by_topic(topic))
            qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            with self._lock:
                self._writer.add_topic(topic, msgtype, qos=LATCHED if latched else RELIABLE)
                self.counts[topic] = 0
            self._subs[topic] = self.node.create_subscription(
                cls, topic, lambda raw, t=topic: self._on_message(t, raw), qos, raw=True)
            log.info("recording %s (%s)", topic, msgtype)

    def _on_message(self, topic: str, raw: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            self._last_ns = max(self._last_ns, self.node.get_clock().now().nanoseconds)
            self._writer.write_raw(topic, self._last_ns, raw)
            self.counts[topic] += 1

    def sync(self) -> None:
        """Close the open chunk and sync the file to the disk (the timer calls it every ``sync_period_s``)."""
        with self._lock:
            if not self._closed:
                self._writer.sync()

    @property
    def missing(self) -> list[str]:
        """Wanted topics not (yet) seen on the graph."""
        return [t for t in self.wanted if t not in self._subs and t not in self.skipped]

    def close(self) -> Path:
        """Stop recording and finish the bag; returns its path."""
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
        self._timer.cancel()
        self._sync_timer.cancel()
        for sub in self._subs.values():
            self.node.destroy_subscription(sub)
        self._subs.clear()
        self._writer.close()
        return self.path
