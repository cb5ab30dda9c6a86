"""Progress into a log file: a line every so often with the rate and the time left."""

import io

import pytest

from reinead.errors import ConfigError
from reinead.progress import duration, interval, progress_line, progress_lines


def test_a_line_every_interval_with_the_rate_and_the_time_left():
    """Items that take 25 s each, lines every 60 s: after the 3rd, 6th and 9th of 10 items, each
    with 0.04 items a second and what is left at that rate."""
    ticks = iter(range(0, 1000, 25))
    out = io.StringIO()
    assert list(progress_lines(range(10), "online phase", 10, 60.0, lambda: next(ticks), out)) == list(range(10))
    assert out.getvalue().splitlines() == [
        "online phase: 3/10 (30 %), 0.04 a second, about 2 min 55 s left",
        "online phase: 6/10 (60 %), 0.04 a second, about 1 min 40 s left",
        "online phase: 9/10 (90 %), 0.04 a second, about 25 s left",
    ]
    silent = io.StringIO()
    list(progress_lines(range(10), "quiet", 10, 0.0, lambda: next(ticks), silent))
    assert silent.getvalue() == ""


def test_lines_without_a_total_and_long_durations():
    assert progress_line("grid", 7, None, 14.0) == "grid: 7 done, 0.5 a second"
    assert duration(3 * 3600 + 125) == "3 h 2 min" and duration(59.4) == "59 s"


def test_the_interval_comes_from_the_environment(monkeypatch):
    monkeypatch.setenv("REINEAD_PROGRESS_SECONDS", "5")
    assert interval() == 5.0
    monkeypatch.setenv("REINEAD_PROGRESS_SECONDS", "often")
    with pytest.raises(ConfigError, match="REINEAD_PROGRESS_SECONDS must be a number of seconds, got 'often'"):
        interval()
