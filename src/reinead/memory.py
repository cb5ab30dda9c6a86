"""Peak memory of a piece of work, for the attacks' cost records and the benchmarks.

On a CUDA device this is the peak of the tensors torch allocated there. On the CPU torch's
tensors live in the process's ordinary heap, so it is the peak resident memory of the process
during the work above what it held when the work began, sampled every millisecond from
/proc/self/statm (Linux); elsewhere, the growth of the process's high-water mark.
"""

from __future__ import annotations

import os
import resource
import sys
import threading
from pathlib import Path

import torch

STATM = Path("/proc/self/statm")
MIB = 2**20


def _resident_bytes() -> int:
    return int(STATM.read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _high_water_bytes() -> int:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024  # bytes on macOS, KiB on Linux


class PeakMemory:
    """Context manager; `mib` holds the peak in MiB once the block has run."""

    def __init__(self, device: torch.device | str = "cpu", interval: float = 0.001) -> None:
        self.device, self.interval, self.mib = torch.device(device), interval, 0.0
        self._stop = threading.Event()
        self._peak = self._start = 0
        self._sampler: threading.Thread | None = None

    def __enter__(self) -> PeakMemory:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            self._start = torch.cuda.memory_allocated(self.device)
            torch.cuda.reset_peak_memory_stats(self.device)
        elif STATM.is_file():
            self._start = self._peak = _resident_bytes()
            self._sampler = threading.Thread(target=self._sample, daemon=True)
            self._sampler.start()
        else:
            self._start = _high_water_bytes()
        return self

    def _sample(self) -> None:
        while not self._stop.wait(self.interval):
            self._peak = max(self._peak, _resident_bytes())

    def __exit__(self, *exc: object) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
            peak = torch.cuda.max_memory_allocated(self.device)
        elif self._sampler is not None:
            self._stop.set()
            self._sampler.join()
            peak = max(self._peak, _resident_bytes())
        else:
            peak = _high_water_bytes()
        self.mib = max(0, peak - self._start) / MIB
