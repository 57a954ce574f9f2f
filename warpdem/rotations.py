"""Quaternion helpers on the host (numpy, vectorised), stored (x, y, z, w) as Warp does.

The engine keeps its host code free of scipy so that it runs on machines that only have numpy.
"""

from __future__ import annotations

import numpy as np


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (..., 4)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4) (broadcasting)."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v by the inverse of unit quaternions q."""
    q = np.asarray(q, dtype=np.float64)
    return quat_rotate(np.concatenate([-q[..., :3], q[..., 3:4]], axis=-1), v)


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (3, 3), by Shepperd's method (stable for all
    rotations: it divides by the largest of the four candidate components)."""
    m = np.asarray(m, dtype=np.float64)
    trace = np.trace(m)
    candidates = np.array([m[0, 0], m[1, 1], m[2, 2], trace])
    k = int(np.argmax(candidates))
    if k == 3:
        w = 0.5 * np.sqrt(1.0 + trace)
        x = (m[2, 1] - m[1, 2]) / (4 * w)
        y = (m[0, 2] - m[2, 0]) / (4 * w)
        z = (m[1, 0] - m[0, 1]) / (4 * w)
    elif k == 0:
        x = 0.5 * np.sqrt(1.0 + 2 * m[0, 0] - trace)
        w = (m[2, 1] - m[1, 2]) / (4 * x)
        y = (m[0, 1] + m[1, 0]) / (4 * x)
        z = (m[0, 2] + m[2, 0]) / (4 * x)
    elif k == 1:
        y = 0.5 * np.sqrt(1.0 + 2 * m[1, 1] - trace)
        w = (m[0, 2] - m[2, 0]) / (4 * y)
        x = (m[0, 1] + m[1, 0]) / (4 * y)
        z = (m[1, 2] + m[2, 1]) / (4 * y)
    else:
        z = 0.5 * np.sqrt(1.0 + 2 * m[2, 2] - trace)
        w = (m[1, 0] - m[0, 1]) / (4 * z)
        x = (m[0, 2] + m[2, 0]) / (4 * z)
        y = (m[1, 2] + m[2, 1]) / (4 * z)
    q = np.array([x, y, z, w])
    return q / np.linalg.norm(q)


def random_quaternions(count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` rotations uniformly distributed on SO(3): normalised 4-D Gaussian vectors (the
    Gaussian is isotropic, so its direction is uniform on the 3-sphere, which covers SO(3) twice)."""
    q = rng.normal(size=(count, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)
