"""A causal smoothing filter on the estimated pose: the One Euro filter (no ROS).

Casiez, Roussel & Vogel, "1 euro filter: a simple speed-based low-pass filter for noisy
input in interactive systems", CHI 2012. A first-order low-pass whose cutoff rises with
the signal's speed: cutoff = min_cutoff + beta * |filtered derivative|. Slow motion is
smoothed hard (the network's shake is at rest as much as in motion), fast motion passes
with little lag. Positions are filtered per joint as 3-vectors (speed in m/s); orientations
per joint on the sphere (slerp towards the new value, speed in rad/s), so they stay unit.

``order`` > 1 runs that many such stages in a row, each at ``order`` times the cutoff:
the delay at low frequencies stays that of one stage at the cutoff (a first-order
low-pass delays by 1 / (2 pi f_c), stages add), while the shake, whose third derivative
lives at the highest frequencies, falls off as f^-order instead of f^-1.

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
    order: int = 1                    # stages in a row (1: the One Euro filter as published)

    def check(self, where: str) -> list[str]:
        bad = []
        if isinstance(self.order, bool) or not isinstance(self.order, int) or self.order < 1:
            bad.append(f"{where}.order: must be an integer >= 1")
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
        self._q: list[np.ndarray] = []          # each stage's previous output, once _frame is set
        self._p: list[np.ndarray] = []
        self._dq = np.zeros(0)                  # filtered speeds, (21,) rad/s and m/s
        self._dp = np.zeros(0)

    def _alpha(self, speed: np.ndarray) -> np.ndarray:
        s = self.settings
        return smoothing_factor(s.order * (s.min_cutoff_hz + s.beta * speed), self.dt)

    def step(self, frame: int, orientations: np.ndarray, positions: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """Filtered (orientations, positions) at model frame ``frame``."""
        q = rot.canonical(np.asarray(orientations, dtype=np.float64))
        p = np.asarray(positions, dtype=np.float64)
        if not self.settings.enabled:
            return q, p
        stages = self.settings.order
        if self._frame is None or frame != self._frame + 1:
            self._frame, self._q, self._p = frame, [q] * stages, [p] * stages
            self._dq = np.zeros(q.shape[:-1])
            self._dp = np.zeros(p.shape[:-1])
            return q, p
        # The speed is the input's against the first stage's last output (the One Euro
        # derivative); every stage's cutoff follows it.
        # (angle_between and slerp take q and -q as one rotation: no sign fixing here.)
        a_d = smoothing_factor(self.settings.d_cutoff_hz, self.dt)
        wq = rot.angle_between(self._q[0], q) / self.dt
        wp = np.linalg.norm(p - self._p[0], axis=-1) / self.dt
        self._dq = self._dq + a_d * (wq - self._dq)
        self._dp = self._dp + a_d * (wp - self._dp)
        aq, ap = self._alpha(self._dq), self._alpha(self._dp)[..., None]
        for k in range(stages):
            q = rot.slerp(self._q[k], q, aq)
            p = self._p[k] + ap * (p - self._p[k])
            self._q[k], self._p[k] = q, p
        self._frame = frame
        return rot.canonical(q), p
