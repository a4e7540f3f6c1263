"""``StampClock``: local receive time mapped onto the samples' own stamp clock."""

from __future__ import annotations

from collections import deque


class StampClock:
    """Maps local receive time onto the samples' stamp clock.

    The estimator's silence checks (``Estimator.tick``) need "now" on the stamps' own
    clock, which for a bag replay or a rig without time sync is not the receiver's clock.
    Transport delay is never negative, so the smallest (receive - stamp) over the last
    ``window`` samples is the offset.
    """

    def __init__(self, window: int = 300):
        self.window = int(window)
        # Sliding-window minimum: (sample number, offset) with increasing offsets, so the
        # front is the minimum (every sample is observed: a min over the window per
        # sample cost more than the rest of the node's bookkeeping).
        self._mins: deque[tuple[int, float]] = deque()
        self._n = 0

    def observe(self, receive: float, stamp: float) -> None:
        d = receive - stamp
        mins = self._mins
        if mins and abs(d - mins[0][1]) > 5.0:
            mins.clear()                # the stamps jumped (bag loop, new clock): start over
        while mins and mins[-1][1] >= d:
            mins.pop()
        mins.append((self._n, d))
        if mins[0][0] <= self._n - self.window:
            mins.popleft()
        self._n += 1

    def stamp_now(self, receive: float) -> float | None:
        return receive - self._mins[0][1] if self._mins else None
