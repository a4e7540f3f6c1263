"""Quaternion and rotation math, vectorised over leading axes.

Quaternions are numpy arrays (w, x, y, z), Hamilton convention, as transforms3d uses.
They rotate column vectors: v' = q v q*. Converting to geometry_msgs order (x, y, z, w)
happens only in ``fusion_poser_ros.ros.conversions``.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def normalize(q: Array) -> Array:
    """Unit quaternions; raises on zero or non-finite input so bad data never propagates."""
    q = np.asarray(q, dtype=np.float64)
    # What np.linalg.norm computes, without its overhead; min/max: NaN fails the >=.
    n = np.sqrt(np.sum(q * q, axis=-1, keepdims=True))
    if n.size and not (n.min() >= 1e-12 and n.max() < np.inf):
        raise ValueError("quaternion with zero or non-finite norm")
    return q / n


def identity(shape: tuple[int, ...] = ()) -> Array:
    q = np.zeros(shape + (4,))
    q[..., 0] = 1.0
    return q


def conjugate(q: Array) -> Array:
    return np.asarray(q) * np.array([1.0, -1.0, -1.0, -1.0])


# Hamilton product as a bilinear table: (a * b)_k = sum_ij a_i b_j _HAMILTON[4 i + j, k].
_HAMILTON = np.zeros((16, 4))
for _i, _j, _k, _sign in (
        (0, 0, 0, 1), (1, 1, 0, -1), (2, 2, 0, -1), (3, 3, 0, -1),
        (0, 1, 1, 1), (1, 0, 1, 1), (2, 3, 1, 1), (3, 2, 1, -1),
        (0, 2, 2, 1), (1, 3, 2, -1), (2, 0, 2, 1), (3, 1, 2, 1),
        (0, 3, 3, 1), (1, 2, 3, 1), (2, 1, 3, -1), (3, 0, 3, 1)):
    _HAMILTON[4 * _i + _j, _k] = _sign

# Up to this many input values (per argument) multiply, rotate and to_matrix use one outer
# product and one small matmul of a product table (~5 numpy calls, against ~40 of the
# component form, whose per-call overhead dominates on a live frame's ~21 quaternions);
# above it the component form is faster (memory-bound, no 10- to 30-wide temporaries).
_SMALL = 2048


def multiply(a: Array, b: Array) -> Array:
    """Hamilton product a * b (apply b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size <= _SMALL and b.size <= _SMALL:     # (np.broadcast_shapes alone costs ~3 us)
        outer = a[..., :, None] * b[..., None, :]
        return outer.reshape(outer.shape[:-2] + (16,)) @ _HAMILTON
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def cross(a: Array, b: Array) -> Array:
    # Explicit components: np.cross costs ~80 us per call on the tiny arrays of a live frame.
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


# The rotation matrix is quadratic in q: m = I + (q_i q_j over i <= j) @ _MATRIX, products
# in the order ww wx wy wz xx xy xz yy yz zz, entries row-major (the 1 - 2 (y y + z z) form,
# as for any q, not only unit ones).
_PAIR_I, _PAIR_J = np.triu_indices(4)
_MATRIX = np.zeros((10, 9))
for _entry, _terms in enumerate((
        ((7, -2), (9, -2)), ((5, 2), (3, -2)), ((6, 2), (2, 2)),
        ((5, 2), (3, 2)), ((4, -2), (9, -2)), ((8, 2), (1, -2)),
        ((6, 2), (2, -2)), ((8, 2), (1, 2)), ((4, -2), (7, -2)))):
    for _pair, _coef in _terms:
        _MATRIX[_pair, _entry] = _coef
# The same for rotate: (q_i q_j v_k) @ _ROTATE = (m - I) v, rows pair-major.
_ROTATE = _MATRIX.reshape(10, 3, 3).transpose(0, 2, 1).reshape(30, 3)
_MATRIX_DIAG = np.array([0, 4, 8])


def rotate(q: Array, v: Array) -> Array:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if q.size <= _SMALL and v.size <= _SMALL:
        # v + (to_matrix(q) - I) v as one table of the products q_i q_j v_k (5 calls).
        o = (q[..., _PAIR_I] * q[..., _PAIR_J])[..., :, None] * v[..., None, :]
        return v + o.reshape(o.shape[:-2] + (30,)) @ _ROTATE
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def to_matrix(q: Array) -> Array:
    q = np.asarray(q, dtype=np.float64)
    if q.size <= _SMALL:
        m = (q[..., _PAIR_I] * q[..., _PAIR_J]) @ _MATRIX
        m[..., _MATRIX_DIAG] += 1.0
        return m.reshape(q.shape[:-1] + (3, 3))
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


# Shepperd's method, branch-free: the symmetric matrix K = 4 q q^T of a rotation matrix is
# linear in its 9 entries (K = 1 (diagonal) + m @ _SHEPPERD, m row-major), and each
# row of K is q scaled by 4 q_k; the row with the largest diagonal is the best conditioned.
_SHEPPERD = np.zeros((9, 16))
for _row, _col, _entries in (
        (0, 0, ((0, 1), (4, 1), (8, 1))), (1, 1, ((0, 1), (4, -1), (8, -1))),
        (2, 2, ((0, -1), (4, 1), (8, -1))), (3, 3, ((0, -1), (4, -1), (8, 1))),
        (0, 1, ((7, 1), (5, -1))), (0, 2, ((2, 1), (6, -1))), (0, 3, ((3, 1), (1, -1))),
        (1, 2, ((1, 1), (3, 1))), (1, 3, ((2, 1), (6, 1))), (2, 3, ((5, 1), (7, 1)))):
    for _entry, _sign in _entries:
        _SHEPPERD[_entry, 4 * _row + _col] = _sign
        _SHEPPERD[_entry, 4 * _col + _row] = _sign
_DIAG4 = np.array([0, 5, 10, 15])


def from_matrix(m: Array) -> Array:
    """Rotation matrices (..., 3, 3) to unit quaternions with w >= 0 (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    k = m.reshape(-1, 9) @ _SHEPPERD
    diag = k[:, _DIAG4] + 1.0
    k[:, _DIAG4] = diag
    # The row of the largest of trace, m00, m11, m22 (K's diagonal, in that order).
    best = np.argmax(diag, axis=1)
    out = k.reshape(-1, 4, 4)[np.arange(len(best)), best]
    # One factor: |row| = 4 |q_k| normalises, the sign makes w >= 0.
    out *= np.where(out[:, :1] < 0, -1.0, 1.0) / np.sqrt(np.sum(out * out, axis=1,
                                                                 keepdims=True))
    return out.reshape(m.shape[:-2] + (4,))


def from_axis_angle(axis: Array, angle: Array) -> Array:
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def from_rotvec(rv: Array) -> Array:
    rv = np.asarray(rv, dtype=np.float64)
    angle = np.linalg.norm(rv, axis=-1)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 near zero keeps tiny rotations exact.
    k = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
    return np.concatenate([np.cos(half)[..., None], rv * k[..., None]], axis=-1)


def to_rotvec(q: Array) -> Array:
    q = np.asarray(q, dtype=np.float64)
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 0])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return q[..., 1:] * k[..., None]


_AXES = {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}


def from_euler(angles: Array, order: str) -> Array:
    """Intrinsic rotations in ``order`` (e.g. "zyx": R = Rz(a0) Ry(a1) Rx(a2)), radians.

    This is the convention of BVH channel lists and ASF/AMC dof lists: the first named
    axis is outermost.
    """
    angles = np.asarray(angles, dtype=np.float64)
    order = order.lower()
    if len(order) != angles.shape[-1] or any(c not in _AXES for c in order):
        raise ValueError(f"bad Euler order {order!r} for {angles.shape[-1]} angles")
    q = identity(angles.shape[:-1])
    for i, c in enumerate(order):
        q = multiply(q, from_axis_angle(_AXES[c], angles[..., i]))
    return q


def angle_between(a: Array, b: Array) -> Array:
    """Geodesic angle (radians) between rotations; q and -q are the same rotation."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def yaw(q: Array) -> Array:
    """Heading about +z: the angle of the rotated x axis projected on the ground plane."""
    fwd = rotate(q, np.array([1.0, 0.0, 0.0]))
    return np.arctan2(fwd[..., 1], fwd[..., 0])


def twist_yaw(q: Array) -> Array:
    """Heading about +z as the twist of q about the vertical (swing-twist): q = R_z(theta) S
    with S's axis horizontal, theta = 2 atan2(q_z, q_w).

    Equals ``yaw`` for a rotation that only pitches or only rolls after its yaw, and stays
    defined when the x axis is vertical (lying on the back or front), where ``yaw``'s
    projection shrinks to nothing; it is undefined only upside down (z axis straight down).
    """
    q = np.asarray(q, dtype=np.float64)
    theta = 2.0 * np.arctan2(q[..., 3], q[..., 0])
    return np.arctan2(np.sin(theta), np.cos(theta))          # into (-pi, pi]


def from_yaw(theta: Array) -> Array:
    return from_axis_angle(np.array([0.0, 0.0, 1.0]), np.asarray(theta))


def between_vectors(a: Array, b: Array) -> Array:
    """Smallest rotation taking direction a onto direction b."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    xyz = np.cross(a, b)
    anti = w[..., 0] < 1e-9
    if np.any(anti):
        # Opposite directions: any axis perpendicular to a works.
        alt = np.cross(a, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(alt, axis=-1, keepdims=True) < 1e-6
        alt = np.where(small, np.cross(a, np.array([0.0, 1.0, 0.0])), alt)
        xyz = np.where(anti[..., None], alt, xyz)
        w = np.where(anti[..., None], 0.0, w)
    return normalize(np.concatenate([w, xyz], axis=-1))


def slerp(a: Array, b: Array, t: Array) -> Array:
    """Spherical interpolation between unit quaternions, shortest path."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    safe = np.where(near, 1.0, sin_t)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    return normalize(wa * a + wb * b)


def to_6d(q: Array) -> Array:
    """First two columns of the rotation matrix (Zhou et al. 2019), flattened to 6 values."""
    m = to_matrix(q)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def canonical(q: Array) -> Array:
    """Sign-fixed quaternions (w >= 0) so equal rotations compare equal."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.where(q[..., :1] < 0, -1.0, 1.0)
