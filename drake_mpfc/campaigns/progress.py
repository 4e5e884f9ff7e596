"""The progress bar of a campaign: runs done, failed, rate and time left, on a terminal."""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):  # NaN, inf
        return "?"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}" if hours else f"{rest // 60}:{rest % 60:02d}"


class Progress:
    """A one-line bar over ``total`` runs on ``stream`` (default stderr), drawn only when
    ``enabled`` (default: when the stream is a terminal)."""

    def __init__(self, total: int, enabled: bool | None = None, stream=None, width: int = 30):
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.total, self.enabled, self.width = int(total), bool(enabled), width
        self.start = time.perf_counter()
        self._drawn = False

    def line(self, done: int, failed: int, elapsed: float) -> str:
        """The bar's text after ``done`` runs (``failed`` of them errors) in ``elapsed`` s."""
        fraction = done / self.total if self.total else 1.0
        filled = int(round(fraction * self.width))
        rate = done / elapsed if elapsed > 0 else float("nan")
        left = (self.total - done) / rate if rate > 0 else float("nan")
        return (f"[{'#' * filled}{'-' * (self.width - filled)}] {done}/{self.total} runs, "
                f"{failed} failed, {rate:.2f} runs/s, {_clock(elapsed)} elapsed, "
                f"{_clock(left)} left")

    def update(self, done: int, failed: int) -> None:
        if not self.enabled:
            return
        text = self.line(done, failed, time.perf_counter() - self.start)
        self.stream.write("\r" + text)
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
