"""Quaternion helpers against independent formulations (matrices, scipy)."""

import numpy as np
from scipy.spatial.transform import Rotation

from fusion_poser_ros import rotations as rot

RNG = np.random.default_rng(7)


def test_rotate_multiply_matrix_agree_with_scipy():
    q = rot.normalize(RNG.normal(size=(50, 4)))
    v = RNG.normal(size=(50, 3))
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]])           # scipy: (x, y, z, w)
    np.testing.assert_allclose(rot.rotate(q, v), ref.apply(v), atol=1e-12)
    np.testing.assert_allclose(rot.to_matrix(q), ref.as_matrix(), atol=1e-12)
    p = rot.normalize(RNG.normal(size=(50, 4)))
    both = Rotation.from_quat(p[:, [1, 2, 3, 0]]) * ref
    np.testing.assert_allclose(rot.rotate(rot.multiply(p, q), v), both.apply(v), atol=1e-12)
    np.testing.assert_allclose(rot.angle_between(rot.from_matrix(rot.to_matrix(q)), q), 0,
                               atol=1e-6)


def test_euler_order_is_intrinsic_first_axis_outermost():
    a = np.radians([30.0, -50.0, 70.0])
    ref = Rotation.from_euler("ZYX", a)                   # upper case: intrinsic
    q = rot.from_euler(a, "zyx")
    np.testing.assert_allclose(rot.to_matrix(q), ref.as_matrix(), atol=1e-12)


def test_q_and_minus_q_are_the_same_rotation_and_slerp_ends():
    q = rot.normalize(RNG.normal(size=(10, 4)))
    assert np.allclose(rot.angle_between(q, -q), 0.0, atol=1e-6)
    p = rot.normalize(RNG.normal(size=(10, 4)))
    assert np.allclose(rot.angle_between(rot.slerp(q, p, np.zeros(10)), q), 0, atol=1e-6)
    assert np.allclose(rot.angle_between(rot.slerp(q, p, np.ones(10)), p), 0, atol=1e-6)
    half = rot.slerp(q, p, np.full(10, 0.5))
    np.testing.assert_allclose(rot.angle_between(q, half), rot.angle_between(half, p), atol=1e-6)


def test_yaw_and_between_vectors():
    theta = np.array([-3.0, -1.0, 0.0, 0.5, 3.1])
    np.testing.assert_allclose(rot.yaw(rot.from_yaw(theta)), theta, atol=1e-12)
    a, b = RNG.normal(size=(20, 3)), RNG.normal(size=(20, 3))
    got = rot.rotate(rot.between_vectors(a, b), a)
    np.testing.assert_allclose(got / np.linalg.norm(got, axis=1, keepdims=True),
                               b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-9)
    anti = rot.between_vectors(np.array([0, 0, 1.0]), np.array([0, 0, -1.0]))
    np.testing.assert_allclose(rot.rotate(anti, [0, 0, 1.0]), [0, 0, -1.0], atol=1e-12)


def test_from_matrix_inverts_to_matrix_to_the_canonical_quaternion():
    """Every Shepperd case (identity, 180 deg about each axis, near 180 deg, random) and
    leading axes: the w >= 0 quaternion back, unit, to rounding."""
    q = list(rot.normalize(RNG.normal(size=(200, 4))))
    q += [np.eye(4)[i] for i in range(4)]                  # identity, 180 deg about x, y, z
    near = RNG.normal(size=(50, 4))
    near[:, 0] = RNG.normal(scale=1e-9, size=50)           # within 1e-7 deg of 180
    q += list(rot.normalize(near))
    q = np.array(q)
    back = rot.from_matrix(rot.to_matrix(q))
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-15)
    # at w ~ 0 both signs are the rotation: compare the matrices there
    far = np.abs(q[:, 0]) > 1e-6
    np.testing.assert_allclose(back[far], rot.canonical(q[far]), atol=1e-12)
    np.testing.assert_allclose(rot.to_matrix(back), rot.to_matrix(q), atol=1e-12)
    batch = q[:210].reshape(2, 5, 21, 4)
    np.testing.assert_allclose(rot.from_matrix(rot.to_matrix(batch)),
                               rot.from_matrix(rot.to_matrix(q[:210])).reshape(batch.shape))
    assert rot.from_matrix(np.eye(3)).tolist() == [1.0, 0.0, 0.0, 0.0]


def test_small_and_large_arrays_give_the_same_products():
    """multiply and rotate switch formulation with the array size (_SMALL): same results."""
    n = rot._SMALL // 2                                    # quaternions: large path
    a, b = rot.normalize(RNG.normal(size=(2, n, 4)))
    v = RNG.normal(size=(n, 3))
    big_q, big_v = rot.multiply(a, b), rot.rotate(a, v)
    small_q = np.concatenate([rot.multiply(a[i:i + 21], b[i:i + 21]) for i in range(0, n, 21)])
    small_v = np.concatenate([rot.rotate(a[i:i + 21], v[i:i + 21]) for i in range(0, n, 21)])
    np.testing.assert_allclose(small_q, big_q, atol=1e-15)
    np.testing.assert_allclose(small_v, big_v, atol=1e-14)
    np.testing.assert_allclose(big_v, np.einsum("nij,nj->ni", rot.to_matrix(a), v), atol=1e-14)
    small_m = np.concatenate([rot.to_matrix(a[i:i + 21]) for i in range(0, n, 21)])
    np.testing.assert_allclose(small_m, rot.to_matrix(a), atol=1e-15)
    # broadcasting either way, and plain sequences
    np.testing.assert_allclose(rot.rotate(a[:3], [1.0, 2.0, 3.0]),
                               rot.rotate(a[:3], np.tile([1.0, 2.0, 3.0], (3, 1))))
    np.testing.assert_allclose(rot.multiply(a[0], b[:4]), rot.multiply(np.tile(a[0], (4, 1)),
                                                                       b[:4]))
    np.testing.assert_allclose(rot.cross(np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), [0, 0, 1.0])
