"""Progress of a run as lines, for runs whose bars would interleave (a sweep's trials).

``PhaseLog(name)`` prints ``<name>: <phase> <done>/<total> <unit> (<rate>, ETA <t>)`` when a
phase starts, when it ends, and between at most every ``every`` seconds and at least whenever
there is news that old: so a trial inside a sweep says what it is doing (rendering demos,
encoding them, behaviour cloning, sampling DAPG iteration k, evaluating) without flooding the
sweep's output. The trainer, the demo renderer, the feature cache and the sampler report to it;
and where a step gives no news (an encoder compiling, demos being generated), a heartbeat
thread repeats the status after ``every`` seconds of silence, so no line is ever older than that.
Use it as a context manager (the heartbeat stops on exit).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Callable


def human_duration(s: float) -> str:
    """A duration as a person reads it: ``45 s``, ``12.5 min``, ``5.3 h``, ``121 days``, ``52 years``
    (``?`` when unknown); every printed time (ETAs, the cost estimate) goes through it."""
    if not math.isfinite(s):
        return "?"
    s = max(0.0, s)
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    if s < 48 * 3600:
        return f"{s / 3600:.1f} h"
    days = s / 86400
    if days < 365:
        return f"{days:,.0f} days"
    return f"{days / 365.25:,.0f} years"


_duration = human_duration


class PhaseLog:
    """Throttled phase-and-count lines for one run (see the module docstring)."""

    def __init__(
        self, name: str, *, every: float = 20.0, emit: Callable[[str], None] | None = None, heartbeat: bool = True
    ) -> None:
        self.name, self.every = name, every
        self.emit = emit or (lambda line: print(line, file=sys.stderr, flush=True))
        self.phase, self.total, self.unit, self.done, self.note = "starting", 0, "", 0, ""
        self._t0 = self._last = self._news = time.perf_counter()
        self.lines = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._beat = threading.Thread(target=self._heartbeat, daemon=True) if heartbeat and every > 0 else None
        if self._beat is not None:
            self._beat.start()

    def __enter__(self) -> PhaseLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the heartbeat."""
        self._stop.set()
        if self._beat is not None and self._beat is not threading.current_thread():
            self._beat.join(timeout=5)

    def _heartbeat(self) -> None:
        while not self._stop.wait(min(1.0, self.every / 4)):
            now = time.perf_counter()
            if now - self._last >= self.every:
                quiet = now - self._news
                self._say(self._status(self.note) + (f" (still working: no news for {quiet:.0f} s)"
                                                     if quiet >= self.every else ""))  # fmt: skip

    def _say(self, text: str) -> None:
        with self._lock:
            self._last = time.perf_counter()
            self.lines += 1
            self.emit(f"{self.name}: {text}")

    def start(self, phase: str, total: int, unit: str, *, quiet: bool = False) -> None:
        """Begin ``phase`` of ``total`` ``unit``; printed unless ``quiet`` and printed recently
        (a phase that recurs every iteration, shown only when its turn comes to be reported)."""
        self.phase, self.total, self.unit, self.done, self.note = phase, total, unit, 0, ""
        self._t0 = self._news = time.perf_counter()
        if not quiet or time.perf_counter() - self._last >= self.every:
            self._say(f"{phase}: 0/{total} {unit}")

    def update(self, done: int, note: str = "") -> None:
        """``done`` of the phase's units are finished; printed when the last line is ``every`` old."""
        self.done, self.note = done, note
        self._news = time.perf_counter()
        if self._news - self._last >= self.every:
            self._say(self._status(note))

    def end(self, note: str = "", *, quiet: bool = False) -> None:
        """The phase is over (``note``: its result); ``quiet`` as in ``start``."""
        self.done = self.total
        if not quiet or time.perf_counter() - self._last >= self.every:
            self._say(self._status(note, final=True))

    def _status(self, note: str, final: bool = False) -> str:
        spent = time.perf_counter() - self._t0
        rate = self.done / spent if spent > 0 else 0.0
        eta = "" if final or rate <= 0 else f", ETA {_duration((self.total - self.done) / rate)}"
        tail = f" ({rate:.2f} {self.unit}/s{eta})" if not final else f" in {_duration(spent)}"
        return f"{self.phase}: {self.done}/{self.total} {self.unit}{tail}" + (f"; {note}" if note else "")
