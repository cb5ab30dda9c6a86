"""Progress bars for long work: tqdm on a terminal, silent when output is piped or under CI."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate over `items` with a progress bar on stderr when it is a terminal."""
    quiet = not sys.stderr.isatty() or os.environ.get("CI") == "true"
    return iter(tqdm(items, desc=description, total=total, disable=quiet, leave=False, dynamic_ncols=True))
