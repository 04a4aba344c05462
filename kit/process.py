"""Process plumbing every ``tetra`` command shares: signals, logging, background threads.

- :func:`stop_on_signals`: SIGINT and SIGTERM set an event for the duration of a ``with`` block; the handlers
  that were there before are put back on leaving it (tests run commands in-process).
- :func:`logging_to_stderr`: one log format for every command; optionally through a queue, so a log call on a
  real-time thread never waits for stderr or the journal; the root logger is restored on leaving the block.
- :class:`BackgroundLoop`: the one way to own a long-running thread (start once, stop with an event, a bounded
  join).
"""

from __future__ import annotations

import contextlib
import logging
import logging.handlers
import queue
import signal
import threading
from collections.abc import Iterator
from types import FrameType

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
"""The one log line format of every command."""

log = logging.getLogger("tetra")


@contextlib.contextmanager
def stop_on_signals(
    stop: threading.Event | None = None, signals: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
) -> Iterator[threading.Event]:
    """Within the block, the first of ``signals`` sets ``stop`` (a new event if None), logged once; the previous
    handlers are restored on leaving it. Must be entered on the main thread (Python's rule for signal handlers)."""
    event = stop if stop is not None else threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if not event.is_set():
            log.info("signal %s: stopping", signal.Signals(signum).name)
        event.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in signals}
    try:
        yield event
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def logging_to_stderr(level: str | int = logging.INFO, *, queued: bool = False) -> Iterator[None]:
    """Log at ``level`` to stderr in :data:`LOG_FORMAT` within the block, then restore the root logger.

    ``queued`` puts a queue between the loggers and stderr (a listener thread writes), so no log call blocks on
    the stream: the edge's control thread logs this way.
    """
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    stream = logging.StreamHandler()
    stream.setFormatter(logging.Formatter(LOG_FORMAT))
    listener: logging.handlers.QueueListener | None = None
    if queued:
        records: queue.SimpleQueue[logging.LogRecord] = queue.SimpleQueue()
        listener = logging.handlers.QueueListener(records, stream)
        root.handlers = [logging.handlers.QueueHandler(records)]
        listener.start()
    else:
        root.handlers = [stream]
    root.setLevel(level)
    try:
        yield
    finally:
        if listener is not None:
            listener.stop()
        root.handlers = saved[0]
        root.setLevel(saved[1])


class BackgroundLoop:
    """Base for objects that run ``_run()`` on a named daemon thread until :meth:`stop`.

    ``_run`` must return soon after ``self._stop`` is set (wait on it instead of sleeping).
    :meth:`start` and :meth:`stop` are idempotent; :meth:`stop` joins for at most ``JOIN_TIMEOUT`` s so a
    stuck thread never hangs the caller's shutdown (a subclass whose ``_run`` may wait longer on a device sets
    its own bound).
    """

    JOIN_TIMEOUT = 5.0
    """s. Longest :meth:`stop` waits for the thread."""

    def __init__(self, thread_name: str, *, stop_event: threading.Event | None = None) -> None:
        self._thread_name = thread_name
        self._owns_stop = stop_event is None
        self._stop = threading.Event() if stop_event is None else stop_event
        """Set to stop the thread; an event given by the owner (e.g. the process's stop event) is never
        cleared by :meth:`start`, so a stop requested before the start still holds."""
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        raise NotImplementedError

    def start(self) -> None:
        """Start the thread (no-op if it runs)."""
        if self.running:
            return
        if self._owns_stop:
            self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._thread_name, daemon=True)
        self._thread.start()

    def stop(self, timeout: float | None = None) -> None:
        """Ask the thread to stop and wait for it, at most ``timeout`` s (default :attr:`JOIN_TIMEOUT`); a
        no-op if it does not run."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():  # (a thread cannot join itself)
            thread.join(timeout=self.JOIN_TIMEOUT if timeout is None else timeout)
            self._thread = None

    @property
    def running(self) -> bool:
        """True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def thread(self) -> threading.Thread | None:
        """The thread while it runs (its ``native_id`` for scheduling), else None."""
        return self._thread
