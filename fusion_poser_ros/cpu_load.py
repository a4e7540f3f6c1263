"""Bounded CPU burners: N processes that keep cores busy beside the nodes, so live behaviour
is measured on a loaded machine (a VR PC runs a game beside us, a robot its planners).

``CpuLoad(n)`` is a context manager: n processes of pure arithmetic at normal priority,
each stopping when the block ends, when its parent is gone, or after ``max_s`` at most.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time


def _burn(stop, parent: int, max_s: float) -> None:
    end = time.monotonic() + max_s
    x = 1.0001
    while not stop.is_set() and time.monotonic() < end:
        for _ in range(20000):           # ~1 ms of work between checks
            x = x * 1.0000001 % 7.0 + 1.0
        if os.getppid() != parent:       # the parent died: do not outlive it
            return


class CpuLoad:
    """``with CpuLoad(2): ...`` runs two burners for the duration of the block."""

    def __init__(self, processes: int, max_s: float = 900.0):
        if processes < 0:
            raise ValueError(f"load: a number of processes >= 0, got {processes}")
        self.processes = processes
        self.max_s = max_s
        self._ctx = mp.get_context("spawn")     # no inherited ROS or ONNX state
        self._stop = self._ctx.Event()
        self._procs: list = []

    def __enter__(self) -> CpuLoad:
        for _ in range(self.processes):
            p = self._ctx.Process(target=_burn, args=(self._stop, os.getpid(), self.max_s),
                                  daemon=True)
            p.start()
            self._procs.append(p)
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        for p in self._procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.terminate()
        self._procs.clear()
