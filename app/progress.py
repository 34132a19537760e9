"""Progress reporting: a bar per stage on a terminal, plain lines when piped."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ConsoleProgress:
    """Callable ``progress(stage, fraction, message)`` for the CLI.

    On a TTY it redraws one bar per stage; otherwise it prints a plain line
    when the stage changes or every 10 percent.
    """

    def __init__(self, stream: TextIO | None = None, quiet: bool = False):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.quiet = quiet
        self.stage: str | None = None
        self.last_pct = -1
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, fraction: float, message: str = "") -> None:
        if self.quiet:
            return
        pct = int(100 * max(0.0, min(1.0, fraction)) + 1e-9)  # floor: 100% only when done
        if stage != self.stage:
            if self.stage is not None and self.tty:
                self.stream.write("\n")
            self.stage, self.last_pct, self.t0 = stage, -1, time.perf_counter()
        if self.tty:
            n = 30
            fill = int(n * pct / 100)
            bar = "#" * fill + "-" * (n - fill)
            self.stream.write(f"\r{stage:<10} [{bar}] {pct:3d}% {message[:40]:<40}")
            if pct >= 100:
                self.stream.write(f" {time.perf_counter() - self.t0:.1f}s")
            self.stream.flush()
        elif pct >= self.last_pct + 10 or (pct == 100 and self.last_pct != 100):
            self.stream.write(f"{stage}: {pct}% {message}\n")
            self.stream.flush()
        self.last_pct = max(self.last_pct, pct) if not self.tty else pct

    def close(self) -> None:
        if self.tty and self.stage is not None and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()
