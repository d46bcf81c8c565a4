"""Threads joined by bounded queues: how `strasnet predict` overlaps decoding, psi, drawing and encoding.

A :class:`Pipeline` runs each stage in a thread of its own, one item at a time in input order,
handing its result to the next stage through a bounded queue (a slow stage makes the ones before it
wait instead of filling memory). The caller's thread is a stage too: it takes a queue's items with
:meth:`Pipeline.items` and feeds the next queue with :meth:`Pipeline.put`. PyAV, OpenCV and torch
release the GIL while they work, so the stages run on separate cores.

Failure: the first exception raised in any stage (the caller's included, Ctrl-C too) stops every
stage at its next item (a stage busy with an item finishes that item first), and leaving the
``with`` block re-raises it, the original exception with its traceback, in the caller's thread
once every thread has ended. Nothing is written by the pipeline itself: the caller aborts its
outputs then.

A stage's seconds are timed by the stage (its busy time in its own thread, :class:`Clock`);
waiting on a queue is not counted.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Any

POLL_S = 0.05  # how often a blocked stage looks whether the pipeline was stopped
_END = object()  # the item after the last


class Stopped(Exception):
    """Raised inside a stage when another stage failed: it ends the stage's thread."""


class Clock:
    """Seconds spent in each named part, from any thread (each part is timed where it runs)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._lock = threading.Lock()

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            with self._lock:
                self.seconds[name] += dt


class Pipeline:
    """``with Pipeline() as pipe:`` start stages with :meth:`source` and :meth:`stage`, consume with
    :meth:`items`; the block's end waits for every stage and raises the first failure."""

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.error: BaseException | None = None
        self.threads: list[threading.Thread] = []

    # ---------------------------------------------------------------- queues
    @staticmethod
    def queue(size: int) -> queue.Queue:
        """A bounded queue of ``size`` items between two stages."""
        return queue.Queue(maxsize=max(1, int(size)))

    def put(self, q: queue.Queue, item: Any) -> None:
        """Hand ``item`` to the next stage; waits while ``q`` is full, :class:`Stopped` if the pipeline stops."""
        while not self._stop.is_set():
            try:
                q.put(item, timeout=POLL_S)
                return
            except queue.Full:
                continue
        raise Stopped

    def end(self, q: queue.Queue) -> None:
        """Tell the stage reading ``q`` that no more items come."""
        self.put(q, _END)

    def _get(self, q: queue.Queue) -> Any:
        while True:
            try:
                return q.get(timeout=POLL_S)
            except queue.Empty:
                if self._stop.is_set():
                    raise Stopped from None

    def items(self, q: queue.Queue) -> Iterator[Any]:
        """The items of ``q`` in order, until the stage before ends it; in the caller's thread a
        failed stage's exception is raised here."""
        while True:
            try:
                item = self._get(q)
            except Stopped:
                if self.error is not None and threading.current_thread() not in self.threads:
                    raise self.error from None  # the caller's thread: the failure itself
                raise
            if item is _END:
                return
            yield item

    # ---------------------------------------------------------------- stages
    def _fail(self, exc: BaseException) -> None:
        with self._lock:
            if self.error is None:
                self.error = exc
        self._stop.set()

    def _start(self, name: str, body: Callable[[], None]) -> None:
        def run() -> None:
            try:
                body()
            except Stopped:
                pass
            except BaseException as exc:  # noqa: BLE001 - any failure stops the pipeline and reaches the caller
                self._fail(exc)

        thread = threading.Thread(target=run, name=f"predict-{name}", daemon=True)
        self.threads.append(thread)
        thread.start()

    def source(self, name: str, items: Iterable[Any], out: queue.Queue) -> None:
        """A thread that puts every item of ``items`` (iterated in that thread) into ``out``, then ends it."""

        def body() -> None:
            it = iter(items)
            try:
                for item in it:
                    self.put(out, item)
                self.end(out)
            finally:
                close = getattr(it, "close", None)
                if close is not None:
                    close()  # a generator's finally (e.g. a video container) runs now, in this thread

        self._start(name, body)

    def stage(self, name: str, fn: Callable[[Any], Any], inp: queue.Queue, out: queue.Queue | None = None) -> None:
        """A thread that applies ``fn`` to every item of ``inp`` in order and puts the results into
        ``out`` (None: ``fn`` is the last stage)."""

        def body() -> None:
            for item in self.items(inp):
                result = fn(item)
                if out is not None:
                    self.put(out, result)
            if out is not None:
                self.end(out)

        self._start(name, body)

    # ---------------------------------------------------------------- lifetime
    def stop(self) -> None:
        """Stop every stage at its next item and wait for all of them."""
        self._stop.set()
        self.join()

    def join(self) -> None:
        for thread in self.threads:
            while thread.is_alive():
                thread.join(timeout=POLL_S)  # in slices: Ctrl-C still reaches the caller

    def __enter__(self) -> "Pipeline":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._fail(exc)
            self.stop()
            if self.error is not exc and exc_type is Stopped:
                raise self.error from None
            return  # the caller's own exception propagates
        self.join()
        if self.error is not None:
            raise self.error
