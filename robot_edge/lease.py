"""The control lease: one console drives the robot at a time; the others may watch.

Rules (docs/safety.md):

- A console asks for control by sending intents with ``control = "take"``. It gets the lease only when
  the lease is free: never held, released by its holder (``control = "release"``), or its holder has
  gone (its liveliness token disappeared, or it sent no valid intent for ``lease_timeout``).
- While a console holds the lease, only its intents drive the gait; other consoles' drive intents are
  counted as ``not_holder`` and ignored. Any console may still press e-stop.
- Only the holder may reset a latched e-stop.

The lease is plain state advanced by the control loop with the loop's clock; it does no I/O and no
locking (the loop is its only writer).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class ControlLease:
    """Who holds control, since when, and when they were last heard from (edge monotonic s)."""

    timeout: float
    """s. A holder silent this long has gone (EdgeSettings.lease_timeout)."""
    holder: str | None = None
    since: float | None = None
    last_seen: float | None = None
    changes: int = 0
    """Times the lease changed hands (including to free)."""

    def is_free(self, now: float) -> bool:
        """True if nobody holds the lease, or the holder has been silent for ``timeout``."""
        return self.holder is None or (self.last_seen is not None and now - self.last_seen > self.timeout)

    def take(self, console_id: str, now: float) -> bool:
        """Give the lease to ``console_id`` if it is free or already theirs; True if they hold it now."""
        if self.holder == console_id:
            self.last_seen = now
            return True
        if not self.is_free(now):
            return False
        self.holder, self.since, self.last_seen = console_id, now, now
        self.changes += 1
        return True

    def touch(self, console_id: str, now: float) -> None:
        """The holder was heard from (a valid intent)."""
        if self.holder == console_id:
            self.last_seen = now

    def release(self, console_id: str) -> bool:
        """``console_id`` gives the lease up (or lost its liveliness). True if it was the holder."""
        if self.holder != console_id:
            return False
        self.holder = self.since = self.last_seen = None
        self.changes += 1
        return True

    def expire(self, now: float) -> str | None:
        """Drop a holder silent for ``timeout``; returns the dropped id, or None."""
        if self.holder is not None and self.last_seen is not None and now - self.last_seen > self.timeout:
            gone = self.holder
            self.release(gone)
            return gone
        return None
