"""The One Euro output filter (fusion_poser_ros.runtime.output_filter): analytical truths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion_poser_ros import rotations as rot
from fusion_poser_ros.runtime.output_filter import (
    OutputFilterSettings,
    PoseFilter,
    smoothing_factor,
)

DT = 1 / 30
J = 21


def run(f, qs, ps, frames=None):
    frames = range(len(qs)) if frames is None else frames
    out = [f.step(k, q, p) for k, q, p in zip(frames, qs, ps, strict=True)]
    return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])


def test_a_still_pose_passes_unchanged_and_off_is_identity():
    rng = np.random.default_rng(0)
    q = rot.canonical(rot.normalize(rng.normal(size=(J, 4))))
    p = rng.normal(size=(J, 3))
    for s in (OutputFilterSettings(), OutputFilterSettings(enabled=False)):
        qo, po = run(PoseFilter(s, DT), [q] * 20, [p] * 20)
        np.testing.assert_allclose(po, np.broadcast_to(p, po.shape), atol=1e-12)
        assert rot.angle_between(qo, q).max() < 1e-7
    noisy = p + rng.normal(scale=0.01, size=(20, J, 3))
    _, po = run(PoseFilter(OutputFilterSettings(enabled=False), DT), [q] * 20, noisy)
    np.testing.assert_array_equal(po, noisy)


def test_at_rest_it_is_a_first_order_low_pass_at_min_cutoff():
    """beta = 0: a step settles as 1 - (1 - a)^n with a = 1 / (1 + 1 / (2 pi fc dt))."""
    s = OutputFilterSettings(min_cutoff_hz=2.0, beta=0.0)
    a = float(smoothing_factor(2.0, DT))
    assert a == pytest.approx(1 / (1 + 1 / (2 * math.pi * 2.0 * DT)))
    p0, p1 = np.zeros((J, 3)), np.ones((J, 3))
    _, po = run(PoseFilter(s, DT), [rot.identity((J,))] * 10, [p0] + [p1] * 9)
    n = np.arange(10)
    want = np.where(n == 0, 0.0, 1 - (1 - a) ** n)
    np.testing.assert_allclose(po[:, 0, 0], want, atol=1e-12)


def test_orientations_follow_the_sphere_and_stay_unit():
    """A steady turn about one axis: outputs stay on that axis, unit, lagging by a
    bounded angle; q and -q inputs are the same rotation."""
    s = OutputFilterSettings()
    angles = np.radians(3.0) * np.arange(60)                 # 90 deg/s
    q = rot.from_axis_angle(np.array([0.0, 0.0, 1.0]), angles)[:, None].repeat(J, axis=1)
    q[1::2] *= -1                                           # sign flips: same rotations
    qo, _ = run(PoseFilter(s, DT), q, np.zeros((60, J, 3)))
    np.testing.assert_allclose(np.linalg.norm(qo, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(qo[..., 1:3], 0.0, atol=1e-12)          # about z only
    lag = rot.angle_between(qo[-1, 0], q[-1, 0])
    assert 0 < lag < np.radians(3.0) * 2                    # under two frames of the turn


def test_noise_at_rest_is_smoothed_and_fast_motion_lags_less():
    rng = np.random.default_rng(1)
    s = OutputFilterSettings(min_cutoff_hz=1.0, beta=2.0)
    q = [rot.identity((J,))] * 200
    noisy = rng.normal(scale=0.01, size=(200, J, 3))
    _, po = run(PoseFilter(s, DT), q, noisy)
    assert po[50:].std() < 0.5 * noisy[50:].std()            # white noise: at least halved
    # A ramp at 0.5 m/s vs 3 m/s: the speed opens the cutoff, so the faster one lags less
    # in time (distance behind / speed).
    lags = []
    for v in (0.5, 3.0):
        ramp = v * DT * np.arange(60)[:, None, None] * np.ones((60, J, 3))
        _, pr = run(PoseFilter(s, DT), q[:60], ramp)
        lags.append((ramp[-1, 0, 0] - pr[-1, 0, 0]) / v)
    assert lags[1] < 0.6 * lags[0]


def test_two_stages_lag_a_slow_ramp_as_one_and_shake_less():
    """order 2 at beta 0: two low-passes at twice the cutoff. A ramp's steady lag is the
    sum of the stages' time constants, 2 / (2 pi 2 fc) = that of one stage at fc; white
    noise's third difference (what the jitter figure measures) falls further."""
    one = OutputFilterSettings(min_cutoff_hz=1.0, beta=0.0)
    two = OutputFilterSettings(min_cutoff_hz=1.0, beta=0.0, order=2)
    q = [rot.identity((J,))] * 300
    ramp = 0.2 * DT * np.arange(300)[:, None, None] * np.ones((300, J, 3))
    lag = {}
    for name, s in (("one", one), ("two", two)):
        _, pr = run(PoseFilter(s, DT), q, ramp)
        lag[name] = (ramp[-1, 0, 0] - pr[-1, 0, 0]) / 0.2             # seconds
    # Discrete stages: each lags (1 - a) / a frames, a the stage's smoothing factor.
    for name, fc, n in (("one", 1.0, 1), ("two", 2.0, 2)):
        a = float(smoothing_factor(fc, DT))
        assert lag[name] == pytest.approx(n * (1 - a) / a * DT, rel=1e-6)
    assert lag["two"] == pytest.approx(lag["one"], rel=0.1)
    rng = np.random.default_rng(2)
    noisy = rng.normal(scale=0.01, size=(300, J, 3))
    shake = {}
    for name, s in (("one", one), ("two", two)):
        _, po = run(PoseFilter(s, DT), q, noisy)
        shake[name] = np.abs(np.diff(po[50:], n=3, axis=0)).mean()
    assert shake["two"] < 0.6 * shake["one"]


def test_a_gap_in_frames_starts_again():
    s = OutputFilterSettings(min_cutoff_hz=0.5, beta=0.0)
    f = PoseFilter(s, DT)
    q = rot.identity((J,))
    f.step(0, q, np.zeros((J, 3)))
    f.step(1, q, np.zeros((J, 3)))
    _, p = f.step(5, q, np.ones((J, 3)))                     # frames 2-4 missing (LOST)
    np.testing.assert_array_equal(p, np.ones((J, 3)))


def test_bad_settings_are_refused_naming_the_key(tmp_path):
    from fusion_poser_ros.config import ConfigError
    from fusion_poser_ros.runtime.settings import DEFAULT_PATH, load_estimator_settings

    text = DEFAULT_PATH.read_text(encoding="utf-8")
    bad = tmp_path / "estimator.yaml"
    bad.write_text(text.replace("  min_cutoff_hz: 1.0", "  min_cutoff_hz: 0"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"estimator\.yaml\.output_filter\.min_cutoff_hz"):
        load_estimator_settings(bad)
    assert "  order: 1 " in text
    bad.write_text(text.replace("  order: 1 ", "  order: 0 "), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"estimator\.yaml\.output_filter\.order"):
        load_estimator_settings(bad)
