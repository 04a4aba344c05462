"""One way to own a background thread: start it once, stop it with an event, join it with a bound."""

from __future__ import annotations

import threading


class BackgroundLoop:
    """Base for objects that run ``_run()`` on a named daemon thread until :meth:`stop`.

    ``_run`` must return soon after ``self._stop`` is set (wait on it instead of sleeping).
    :meth:`start` and :meth:`stop` are idempotent; :meth:`stop` joins for at most ``JOIN_TIMEOUT`` s so a
    stuck thread never hangs the caller's shutdown.
    """

    JOIN_TIMEOUT = 5.0
    """s. Longest :meth:`stop` waits for the thread."""

    def __init__(self, thread_name: str) -> None:
        self._thread_name = thread_name
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        raise NotImplementedError

    def start(self) -> None:
        """Start the thread (no-op if it runs)."""
        if self.running:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._thread_name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Ask the thread to stop and wait for it (no-op if it does not run)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.JOIN_TIMEOUT)
            self._thread = None

    @property
    def running(self) -> bool:
        """True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()
