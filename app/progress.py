"""Progress on the command line: a live bar per stage on a terminal (rich),
plain lines when piped, from the same ``(stage, fraction, message)`` events
the job record and the API report (:mod:`pipeline.progress`)."""

from __future__ import annotations

import sys
import time
from typing import Any, TextIO

from pipeline.progress import overall_percent

#: Piped output prints a stage's line at every this many percent (and at its end).
PIPED_STEP = 10


class ConsoleProgress:
    """Callable ``progress(stage, fraction, message)`` for the CLI.

    On a TTY: one rich bar per stage with percent, elapsed time and time
    left. Otherwise one line when a stage starts, at every
    :data:`PIPED_STEP` percent and when it ends, each with the stage's and
    the whole run's percent and the elapsed seconds.
    """

    def __init__(self, stream: TextIO | None = None, quiet: bool = False):
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.quiet = quiet
        self.stage: str | None = None
        self.printed = -PIPED_STEP  # last percent printed for the current stage (piped)
        self.t0 = self.t_stage = time.perf_counter()
        self._bars: Any = None  # rich.progress.Progress, imported on first use
        self._task: Any = None

    def __call__(self, stage: str, fraction: float, message: str = "") -> None:
        if self.quiet:
            return
        pct = int(100 * max(0.0, min(1.0, fraction)) + 1e-9)  # floor: 100% only when done
        new = stage != self.stage
        if new:
            self.stage, self.printed, self.t_stage = stage, -PIPED_STEP, time.perf_counter()
        if self.tty:
            self._bar(stage, pct, message, new)
        elif new or pct >= self.printed + PIPED_STEP or (pct == 100 and self.printed != 100):
            total = overall_percent(stage, pct)
            self.stream.write(f"{stage}: {pct}% (run {total:.0f}%, {time.perf_counter() - self.t0:.1f} s) "
                              f"{message}\n")
            self.stream.flush()
            self.printed = pct

    def _bar(self, stage: str, pct: int, message: str, new: bool) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        if self._bars is None:
            self._bars = Progress(
                TextColumn("{task.fields[stage]:<9}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[note]}"),
                console=Console(file=self.stream), transient=False,
            )
            self._bars.start()
        if new or self._task is None:
            self._task = self._bars.add_task(stage, total=100, stage=stage, note="")
        self._bars.update(self._task, completed=pct, note=message[:40])

    def close(self) -> None:
        if self._bars is not None:
            self._bars.stop()
            self._bars = None
