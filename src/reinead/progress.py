"""Progress of long work: a tqdm bar on a terminal; into a log file (output piped or redirected,
a run in the background, CI), a line every so often with the rate and the time left.

The interval of those lines is `REINEAD_PROGRESS_SECONDS` (default 60; 0 silences them).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import TextIO, TypeVar

from tqdm import tqdm

from reinead.errors import ConfigError

T = TypeVar("T")

INTERVAL_VARIABLE = "REINEAD_PROGRESS_SECONDS"
DEFAULT_INTERVAL = 60.0


def progress(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate over `items` with a progress bar on stderr when it is a terminal, else with a
    line on stderr every `REINEAD_PROGRESS_SECONDS` (`progress_lines`)."""
    if sys.stderr.isatty() and os.environ.get("CI") != "true":
        return iter(tqdm(items, desc=description, total=total, leave=False, dynamic_ncols=True))
    if total is None and hasattr(items, "__len__"):
        total = len(items)
    return progress_lines(items, description, total, interval())


def interval() -> float:
    """The seconds between two progress lines, from `REINEAD_PROGRESS_SECONDS`."""
    text = os.environ.get(INTERVAL_VARIABLE, str(DEFAULT_INTERVAL))
    try:
        return max(0.0, float(text))
    except ValueError:
        raise ConfigError(f"{INTERVAL_VARIABLE} must be a number of seconds, got {text!r}") from None


def progress_lines(items: Iterable[T], description: str, total: int | None, every: float,
                   clock: Callable[[], float] = time.monotonic, out: TextIO | None = None) -> Iterator[T]:
    """Iterate over `items`, writing a `progress_line` to `out` (stderr) after an item whenever
    `every` seconds have passed since the last line (never when `every` is 0)."""
    start = last = clock()
    for done, item in enumerate(items, 1):
        yield item
        now = clock()
        if every > 0 and now - last >= every:
            last = now
            stream = out or sys.stderr
            stream.write(progress_line(description, done, total, now - start) + "\n")
            stream.flush()


def progress_line(description: str, done: int, total: int | None, elapsed: float) -> str:
    """'online phase: 120/1172 (10 %), 1.41 a second, about 12 min 26 s left' (no estimate without a total)."""
    rate = done / elapsed if elapsed > 0 else float("inf")
    if total is None:
        return f"{description}: {done} done, {rate:.3g} a second"
    left = (total - done) / rate if rate > 0 else float("inf")
    share = f"{100 * done / total:.0f} %"
    return f"{description}: {done}/{total} ({share}), {rate:.3g} a second, about {duration(left)} left"


def duration(seconds: float) -> str:
    """Seconds as '1 h 5 min', '12 min 26 s' or '41 s'."""
    seconds = round(seconds)
    hours, rest = divmod(seconds, 3600)
    minutes, seconds = divmod(rest, 60)
    if hours:
        return f"{hours} h {minutes} min"
    return f"{minutes} min {seconds} s" if minutes else f"{seconds} s"
