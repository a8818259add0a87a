"""A small progress bar on stderr for long loops (shown only on a terminal and
only once a loop has run for a moment, so short runs and logs stay clean).

In a worker process (see swarm_mj/studies/experiments.py) the bars do not draw: they
add their progress to a counter shared with the parent, which draws one bar
for all workers.
"""

from __future__ import annotations

import sys
import time

_shared_counter = None  # a multiprocessing.Value in worker processes

# Rough cost of one step of each kind of loop, relative to a physical-model
# iteration (50 physics steps of a 4-vehicle swarm, about 1.1 ms), so that one
# bar over runs and renders moves at an even pace: a frame at 720p about 75 ms
# (docs/performance.md). A model's iteration: its `weight` in swarm_mj/sim/models.py
# (an ideal iteration is mostly the planner's 0.3 ms).
WORK = {"frame": 70.0}


def report_to(counter) -> None:
    """Make this process's bars add their steps to `counter` instead of drawing."""
    global _shared_counter
    _shared_counter = counter


class Progress:
    def __init__(
        self,
        total: float,
        label: str,
        *,
        delay_s: float = 1.0,
        stream=None,
        weight: float = 1.0,
        percent: bool = False,
    ):
        self.total = max(total, 1)
        self.weight = weight  # what one step adds to a shared counter
        self.percent = percent  # show a share, not a count of steps
        self.label = label
        self.stream = stream or sys.stderr
        self.shared = _shared_counter
        self.enabled = self.shared is not None or self.stream.isatty()
        self.start = time.perf_counter()
        self.delay_s = delay_s
        self.last = 0.0
        self.shown = False
        self.done = 0

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        if self.shared is not None:
            step, self.done = done - self.done, done
            with self.shared.get_lock():
                self.shared.value += step * self.weight
            return
        now = time.perf_counter()
        if now - self.start < self.delay_s or (now - self.last < 0.1 and done < self.total):
            return
        self.last = now
        self.shown = True
        self.draw(done, now - self.start)

    def draw(self, done: int, elapsed: float) -> None:
        frac = min(done / self.total, 1.0)
        bar = "#" * int(30 * frac)
        eta = elapsed * (1 - frac) / frac if frac > 0 else 0.0
        count = f"{frac:4.0%}" if self.percent else f"{done}/{self.total}"
        self.stream.write(f"\r{self.label} [{bar:<30}] {count} {elapsed:5.1f}s eta {eta:5.1f}s")
        self.stream.flush()

    def clear(self) -> None:
        """Wipe the bar's line, so that a message can be printed in its place."""
        if self.shown:
            self.stream.write("\r\033[K")
            self.stream.flush()

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
