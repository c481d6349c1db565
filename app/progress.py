"""Progress of a job on the terminal: a tqdm bar when stderr is a terminal, otherwise a line every 10 updates."""
from __future__ import annotations

import sys

from tqdm import tqdm


def duration(seconds: float) -> str:
    """A time span as people read it: seconds below 90 s, minutes below 90 min, hours above."""
    seconds = int(round(seconds))
    if seconds < 90:
        return f"{seconds} s"
    if seconds < 5400:
        return f"{seconds // 60} min"
    return f"{seconds / 3600:.1f} h"


class ProgressReporter:
    """A job reporter (see `optim.jobs.Reporter`) that draws progress on stderr."""

    def __init__(self, label: str, stream=None, every: int = 10):
        self.label = label
        self.stream = stream or sys.stderr
        self.bar = tqdm(desc=label, unit="update", file=self.stream, dynamic_ncols=True) if self.stream.isatty() else None
        self.every = every

    def __enter__(self) -> "ProgressReporter":
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()

    def on_evaluation(self, event: dict) -> None:
        pass

    def on_update(self, event: dict) -> None:
        stats = event["stats"]
        best = event["best_objective"]
        counts = ", ".join(f"{n} {f}" for f, n in event["evaluations"].items())
        text = (f"{event['phase']} update {event['update']}: best={best:.5g}" if best is not None else
                f"{event['phase']} update {event['update']}: best=-") + \
            f" spread={stats['policy/spread']:.3g} alpha={stats['policy/alpha']:.3g} ({counts} evaluations)"
        if self.bar is not None:
            self.bar.set_postfix_str(text)
            self.bar.update(1)
        elif event["update"] % self.every == 0 or event["update"] == 1:
            print(f"{self.label}: {text}", file=self.stream, flush=True)
