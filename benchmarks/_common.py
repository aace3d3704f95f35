"""Shared helpers of the benchmark scripts: peak memory of this process (and of a process
tree, sampled), and BLAS threads pinned before numpy loads."""

from __future__ import annotations

import os
import resource
import threading
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far [MiB] (ru_maxrss is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class TreeMemory:
    """Samples the summed RSS of this process and all its descendants (worker processes)
    every ``interval`` s; ``peak_mib`` after the block. Needs psutil (a test extra)."""

    def __init__(self, interval: float = 0.1):
        self.interval = interval
        self.peak_mib = 0.0
        self._stop = threading.Event()

    def _sample(self):
        import psutil

        me = psutil.Process()
        while not self._stop.is_set():
            total = 0
            try:
                procs = [me] + me.children(recursive=True)
                for p in procs:
                    try:
                        total += p.memory_info().rss
                    except psutil.Error:
                        pass
            except psutil.Error:
                pass
            self.peak_mib = max(self.peak_mib, total / 2 ** 20)
            time.sleep(self.interval)

    def __enter__(self):
        self._t = threading.Thread(target=self._sample, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
