"""A causal smoothing filter on the estimated pose: the One Euro filter (no ROS).

Casiez, Roussel & Vogel, "1 euro filter: a simple speed-based low-pass filter for noisy
input in interactive systems", CHI 2012. A first-order low-pass whose cutoff rises with
the signal's speed: cutoff = min_cutoff + beta * |filtered derivative|. Slow motion is
smoothed hard (the network's shake is at rest as much as in motion), fast motion passes
with little lag. Positions are filtered per joint as 3-vectors (speed in m/s); orientations
per joint on the sphere (slerp towards the new value, speed in rad/s), so they stay unit.

``PoseFilter`` holds the state between model frames; a gap in the frame numbers (lost
tracking, a new timeline) starts it again from the next value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import rotations as rot


@dataclass
class OutputFilterSettings:
    """``output_filter`` of config/estimator.yaml (docs/results.md measures settings)."""

    enabled: bool = True
    min_cutoff_hz: float = 1.0        # cutoff at rest: lower is smoother and lags more
    beta: float = 2.0                 # cutoff rise per unit speed (per m/s, per rad/s)
    d_cutoff_hz: float = 1.0          # low-pass on the speed estimate itself

    def check(self, where: str) -> list[str]:
        bad = []
        for key in ("min_cutoff_hz", "d_cutoff_hz"):
            if not getattr(self, key) > 0:
                bad.append(f"{where}.{key}: must be > 0")
        if not self.beta >= 0:
            bad.append(f"{where}.beta: must be >= 0")
        return bad


def smoothing_factor(cutoff_hz: np.ndarray | float, dt: float) -> np.ndarray:
    """The exponential smoothing factor of a first-order low-pass at ``cutoff_hz``."""
    tau = 1.0 / (2.0 * math.pi * np.asarray(cutoff_hz, dtype=np.float64))
    return 1.0 / (1.0 + tau / dt)


class PoseFilter:
    """One Euro on (21, 4) orientations and (21, 3) positions, frame by frame."""

    def __init__(self, settings: OutputFilterSettings, dt: float):
        self.settings = settings
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self._frame: int | None = None
        self._q = np.zeros(0)                   # the previous output, once _frame is set
        self._p = np.zeros(0)
        self._dq = np.zeros(0)                  # filtered speeds, (21,) rad/s and m/s
        self._dp = np.zeros(0)

    def _alpha(self, speed: np.ndarray) -> np.ndarray:
        s = self.settings
        return smoothing_factor(s.min_cutoff_hz + s.beta * speed, self.dt)

    def step(self, frame: int, orientations: np.ndarray, positions: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """Filtered (orientations, positions) at model frame ``frame``."""
        q = rot.canonical(np.asarray(orientations, dtype=np.float64))
        p = np.asarray(positions, dtype=np.float64)
        if not self.settings.enabled:
            return q, p
        if self._frame is None or frame != self._frame + 1:
            self._frame, self._q, self._p = frame, q, p
            self._dq = np.zeros(q.shape[:-1])
            self._dp = np.zeros(p.shape[:-1])
            return q, p
        a_d = smoothing_factor(self.settings.d_cutoff_hz, self.dt)
        prev_q = np.where((np.sum(self._q * q, axis=-1) < 0)[..., None], -self._q, self._q)
        wq = rot.angle_between(prev_q, q) / self.dt
        wp = np.linalg.norm(p - self._p, axis=-1) / self.dt
        self._dq = self._dq + a_d * (wq - self._dq)
        self._dp = self._dp + a_d * (wp - self._dp)
        self._q = rot.canonical(rot.slerp(prev_q, q, self._alpha(self._dq)))
        self._p = self._p + self._alpha(self._dp)[..., None] * (p - self._p)
        self._frame = frame
        return self._q, self._p
