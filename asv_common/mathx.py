"""Small math every side needs: angle wrapping, quaternions (w, x, y, z; body -> NED), ZYX Euler angles.

Plain floats and tuples: these run hundreds of times per simulated second in the controllers, where
numpy's per-call overhead would dominate.  Conventions: Hamilton quaternions ``(w, x, y, z)`` that
rotate body (FRD) vectors into local NED; Euler angles are PX4's / aerospace ZYX (yaw, then pitch,
then roll).  ``quat_to_rotmat`` returns a numpy matrix for vectorized callers.
"""

from __future__ import annotations

import math

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def angle_diff(a: float, b: float) -> float:
    """a - b wrapped to [-pi, pi)."""
    return wrap_pi(a - b)


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX Euler angles -> quaternion (body -> NED)."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quat_to_euler(q: Quat) -> Vec3:
    """Quaternion (body -> NED) -> ZYX Euler angles (roll, pitch, yaw)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate v by q (body -> NED when q is the attitude)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 * cross(q.xyz, v)
    tx = 2 * (y * vz - z * vy)
    ty = 2 * (z * vx - x * vz)
    tz = 2 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


def quat_from_two_vectors(a: Vec3, b: Vec3) -> Quat:
    """Shortest rotation taking unit vector a onto unit vector b."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if d < -0.999999:
        # opposite: rotate 180 deg about any axis orthogonal to a
        ax = (1.0, 0.0, 0.0) if abs(a[0]) < 0.9 else (0.0, 1.0, 0.0)
        ox = a[1] * ax[2] - a[2] * ax[1]
        oy = a[2] * ax[0] - a[0] * ax[2]
        oz = a[0] * ax[1] - a[1] * ax[0]
        return quat_normalize((0.0, ox, oy, oz))
    return quat_normalize((1.0 + d, cx, cy, cz))


def quat_to_rotmat(q_wxyz) -> np.ndarray:
    """Rotation matrix of a unit quaternion (w, x, y, z): body vectors -> NED vectors."""
    w, x, y, z = (float(v) for v in q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotate_yaw(v: Vec3, yaw_rad: float) -> Vec3:
    """Rotate a vector about the NED down axis by ``yaw_rad`` (heading frame -> NED)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


__all__ = ["Quat", "TWO_PI", "Vec3", "angle_diff", "quat_conj", "quat_from_euler", "quat_from_two_vectors",
           "quat_mul", "quat_normalize", "quat_rotate", "quat_to_euler", "quat_to_rotmat", "rotate_yaw", "wrap_pi"]
