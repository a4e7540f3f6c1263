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
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n < 1e-12):
        raise ValueError("quaternion with zero or non-finite norm")
    return q / n


def identity(shape: tuple[int, ...] = ()) -> Array:
    q = np.zeros(shape + (4,))
    q[..., 0] = 1.0
    return q


def conjugate(q: Array) -> Array:
    return np.asarray(q) * np.array([1.0, -1.0, -1.0, -1.0])


def multiply(a: Array, b: Array) -> Array:
    """Hamilton product a * b (apply b first, then a)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def cross(a: Array, b: Array) -> Array:
    # Explicit components: np.cross costs ~80 us per call on the tiny arrays of a live frame.
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def rotate(q: Array, v: Array) -> Array:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def to_matrix(q: Array) -> Array:
    q = np.asarray(q, dtype=np.float64)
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


def from_matrix(m: Array) -> Array:
    """Rotation matrices (..., 3, 3) to unit quaternions with w >= 0 (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    tr = np.trace(flat, axis1=1, axis2=2)
    diag = np.stack([tr, flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2]], axis=1)
    best = np.argmax(diag, axis=1)
    for case in range(4):
        idx = best == case
        if not np.any(idx):
            continue
        r = flat[idx]
        if case == 0:
            s = np.sqrt(1.0 + tr[idx]) * 2
            out[idx] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s,
                                 (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s], 1)
        elif case == 1:
            s = np.sqrt(1.0 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2]) * 2
            out[idx] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, 0.25 * s,
                                 (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s], 1)
        elif case == 2:
            s = np.sqrt(1.0 + r[:, 1, 1] - r[:, 0, 0] - r[:, 2, 2]) * 2
            out[idx] = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 0, 1] + r[:, 1, 0]) / s,
                                 0.25 * s, (r[:, 1, 2] + r[:, 2, 1]) / s], 1)
        else:
            s = np.sqrt(1.0 + r[:, 2, 2] - r[:, 0, 0] - r[:, 1, 1]) * 2
            out[idx] = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s,
                                 (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s], 1)
    out *= np.where(out[:, :1] < 0, -1.0, 1.0)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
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
