"""The one progress reporter: on stderr, only when it is a terminal, silent otherwise.

``Progress(message)`` prints one timestamped line per stage (scenario runs, the reproduction);
``Progress.bar(done, total, note)`` rewrites one line in place (sweeps); ``close()`` ends it.
"""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Progress lines on ``stream`` (default stderr) when it is a terminal (or ``enabled``)."""

    def __init__(self, stream=None, enabled: bool | None = None) -> None:
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.enabled = bool(isatty()) if enabled is None else enabled
        self._t0 = time.perf_counter()
        self._open = False

    def __call__(self, message: str) -> None:
        """One line for a stage: ``[  12.3 s] message``."""
        if self.enabled:
            elapsed = time.perf_counter() - self._t0
            print(f"[{elapsed:6.1f} s] {message}", file=self.stream, flush=True)

    def bar(self, done: int, total: int, note: str = "", label: str = "") -> None:
        """Rewrite the bar line: ``label [####----] done/total note, elapsed, ETA``."""
        if not self.enabled:
            return
        frac = done / max(total, 1)
        width = 30
        bar = "#" * int(width * frac) + "-" * (width - int(width * frac))
        el = time.perf_counter() - self._t0
        eta = el / frac - el if frac > 0 else float("nan")
        self.stream.write(f"\r{label} [{bar}] {done}/{total} {note}, {el:.0f}s elapsed, "
                          f"ETA {eta:.0f}s ")
        self.stream.flush()
        self._open = True

    def close(self) -> None:
        """End the bar line (if one was drawn)."""
        if self.enabled and self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False
