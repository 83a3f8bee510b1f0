"""Rotation conversions, vectorised over any leading axes (pure numpy).

Conventions follow Blender: an Euler order ``"XYZ"`` means the X rotation is applied first,
so ``R = R_z @ R_y @ R_x``; the angle array always holds ``(x, y, z)`` in that slot order,
whatever the order. Quaternions are ``(w, x, y, z)``. Matrices act on column vectors.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

FloatArray = npt.NDArray[np.floating]


def axis_rotation(axis: int, angles: FloatArray) -> FloatArray:
    """Rotation matrices about one coordinate axis. ``angles`` (...,) in radians -> (..., 3, 3)."""
    angles = np.asarray(angles, dtype=np.float64)
    c, s = np.cos(angles), np.sin(angles)
    out = np.zeros(angles.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def euler_to_matrix(angles: FloatArray, order: str) -> FloatArray:
    """(..., 3) Euler angles (x, y, z) in radians -> (..., 3, 3), first axis of ``order`` applied first
    (R = R_last @ R_middle @ R_first).

    The closed form Blender itself uses (``eulO_to_mat3``), elementwise over the whole array: one
    sine and cosine per angle, nine products, no stacked 3x3 matrix products.
    """
    angles = np.asarray(angles, dtype=np.float64)
    i, j, k = (_AXIS_INDEX[c] for c in order)
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0  # odd orders turn the other way
    ti, tj, th = sign * angles[..., i], sign * angles[..., j], sign * angles[..., k]
    ci, cj, ch = np.cos(ti), np.cos(tj), np.cos(th)
    si, sj, sh = np.sin(ti), np.sin(tj), np.sin(th)
    cc, cs, sc, ss = ci * ch, ci * sh, si * ch, si * sh
    out = np.empty(angles.shape[:-1] + (3, 3))
    out[..., i, i] = cj * ch
    out[..., i, j] = sj * sc - cs
    out[..., i, k] = sj * cc + ss
    out[..., j, i] = cj * sh
    out[..., j, j] = sj * ss + cc
    out[..., j, k] = sj * cs - sc
    out[..., k, i] = -sj
    out[..., k, j] = cj * si
    out[..., k, k] = cj * ci
    return out


def _order_parity(order: str) -> tuple[int, int, int, float]:
    i, j, k = (_AXIS_INDEX[c] for c in order)
    parity = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    return i, j, k, parity


def matrix_to_euler(matrices: FloatArray, order: str, reference: FloatArray | None = None) -> FloatArray:
    """(..., 3, 3) rotation matrices -> (..., 3) Euler angles (x, y, z) in radians.

    Without ``reference`` the principal solution is returned (middle angle in [-pi/2, pi/2]).
    With ``reference`` (same shape as the result), each frame gets whichever of the two equivalent
    solutions, shifted by whole turns, lies closest to the reference: this keeps curves free of
    flips and 360-degree jumps, as Blender's ``to_euler(order, compat)`` does.
    """
    m = np.asarray(matrices, dtype=np.float64)
    i, j, k, parity = _order_parity(order)
    sin_b = np.clip(-parity * m[..., k, i], -1.0, 1.0)
    cos_b = np.hypot(m[..., k, j], m[..., k, k])  # accurate near lock, where sqrt(1 - sin^2) is not
    b = np.arctan2(sin_b, cos_b)
    regular = cos_b > 1e-7  # closer to lock the first and last angle are ill-conditioned: treat as locked
    a, c = np.empty(b.shape), np.empty(b.shape)  # arrays even for one matrix (arctan2 gives a scalar there)
    np.arctan2(parity * m[..., k, j], m[..., k, k], out=a)
    np.arctan2(parity * m[..., j, i], m[..., i, i], out=c)
    if not np.all(regular):  # gimbal lock: put the whole remaining rotation into the last angle
        lock = ~regular
        a[lock] = 0.0
        c[lock] = np.arctan2(-parity * m[..., i, j][lock], m[..., j, j][lock])
    first = np.empty(m.shape[:-2] + (3,))
    first[..., i], first[..., j], first[..., k] = a, b, c
    if reference is None:
        return first
    reference = np.asarray(reference, dtype=np.float64)
    if not np.all(regular):
        # At gimbal lock only a combination of the first and last angle is fixed: keep the first
        # angle of the reference and solve the last one, so the curves do not spike to 0.
        lock = ~regular
        a_ref = np.broadcast_to(reference[..., i], lock.shape)[lock]
        rest = m[lock] @ np.swapaxes(axis_rotation(i, a_ref), -1, -2) @ np.swapaxes(axis_rotation(j, b[lock]), -1, -2)
        p, q = (k + 1) % 3, (k + 2) % 3
        first[lock, i] = a_ref
        first[lock, k] = np.arctan2(rest[:, q, p], rest[:, p, p])
    second = np.empty_like(first)
    second[..., i], second[..., j], second[..., k] = first[..., i] + np.pi, np.pi - b, first[..., k] + np.pi
    candidates = []
    for sol in (first, second):
        sol = sol + 2.0 * np.pi * np.round((reference - sol) / (2.0 * np.pi))
        candidates.append(sol)
    dist0, dist1 = (squared_lengths(sol - reference)[..., None] for sol in candidates)
    return np.where(dist1 < dist0, candidates[1], candidates[0])


def quaternion_to_matrix(quaternions: FloatArray) -> FloatArray:
    """(..., 4) quaternions (w, x, y, z), normalised here -> (..., 3, 3)."""
    q = np.asarray(quaternions, dtype=np.float64)
    q = q / lengths(q)[..., None]
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quaternion(matrices: FloatArray, reference: FloatArray | None = None) -> FloatArray:
    """(..., 3, 3) -> (..., 4) unit quaternions (w, x, y, z).

    The sign is chosen with ``w >= 0``, or, given ``reference`` quaternions, so that each result
    lies in the same hemisphere as its reference (no sign flips between frames).
    """
    m = np.asarray(matrices, dtype=np.float64)
    trace = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    # Four candidate formulas; pick per element the numerically best (largest denominator).
    cands = np.stack(
        [
            np.stack(
                [1 + trace, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + 2 * m[..., 0, 0] - trace,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 + 2 * m[..., 1, 1] - trace,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 + 2 * m[..., 2, 2] - trace,
                ],
                -1,
            ),
        ],
        axis=-2,
    )  # (..., 4 candidates, 4)
    diag = np.stack([trace, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    q = q / lengths(q)[..., None]
    if reference is None:
        sign = np.where(q[..., :1] < 0, -1.0, 1.0)
    else:
        sign = np.where(np.sum(q * np.asarray(reference), axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return q * sign


def lengths(vectors: FloatArray) -> FloatArray:
    """Euclidean length over the last axis, (..., n) -> (...): as ``np.linalg.norm(v, axis=-1)``,
    faster on stacks of 3-vectors."""
    vectors = np.asarray(vectors, dtype=np.float64)
    if vectors.shape[-1] == 3:  # component by component: 5x faster than einsum over "..." on large stacks
        return np.sqrt(squared_lengths(vectors))
    return np.sqrt(np.einsum("...k,...k->...", vectors, vectors))


def squared_lengths(vectors: FloatArray) -> FloatArray:
    """(..., 3) -> (...) squared lengths, component by component (numpy's sum over 3 is 2-5x slower)."""
    x, y, z = vectors[..., 0], vectors[..., 1], vectors[..., 2]
    return x * x + y * y + z * z


def finite_points(vectors: FloatArray) -> npt.NDArray[np.bool_]:
    """(..., 3) -> (...) where all three components are finite, component by component (numpy's
    reduction over an axis of 3 is an order of magnitude slower)."""
    vectors = np.asarray(vectors)
    return np.isfinite(vectors[..., 0]) & np.isfinite(vectors[..., 1]) & np.isfinite(vectors[..., 2])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``np.cross`` of (..., 3) stacks, component by component (the same numbers, 2x faster)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def matmul3(a: FloatArray, b: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``a @ b`` for stacks of small matrices, (..., m, n) @ (..., n, k), as n broadcast products.

    numpy's stacked matmul calls BLAS once per 3x3 product, and from threads working side by side
    (the cleanup's frame blocks) those calls queue on one lock: several times slower than one thread.
    Elementwise products run in parallel. ``out`` must not overlap ``a`` or ``b``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape[-1] != b.shape[-2]:
        raise ValueError(f"cannot multiply (..., {a.shape[-2]}, {a.shape[-1]}) by (..., {b.shape[-2]}, {b.shape[-1]})")
    shape = np.broadcast_shapes(a.shape[:-2], b.shape[:-2]) + (a.shape[-2], b.shape[-1])
    out = np.empty(shape) if out is None else out
    term = np.empty(shape)
    np.multiply(a[..., :, 0, None], b[..., None, 0, :], out=out)
    for i in range(1, a.shape[-1]):
        np.multiply(a[..., :, i, None], b[..., None, i, :], out=term)
        out += term
    return out


def matmul_components(a: FloatArray, b: FloatArray, out: FloatArray | None = None) -> FloatArray:
    """``a @ b`` for stacks laid out component first: ``a`` (m, n, ...) and ``b`` (n, ...), each
    component's frames side by side; out[i, ...] = sum over j of a[i, j, ...] * b[j, ...]. With ``b``
    (n, k, frames) it is the matrix product, with ``b`` (n, frames) the product with vectors.

    Each term is one elementwise product over whole rows of frames: several times faster than
    :func:`matmul3` on (frames, 3, 3) stacks, whose inner loops run over 3 numbers at a time.
    ``out`` must not overlap ``a`` or ``b``."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape[1] != b.shape[0]:
        raise ValueError(f"cannot multiply ({a.shape[0]}, {a.shape[1]}, ...) by ({b.shape[0]}, ...)")
    shape = (a.shape[0],) + np.broadcast_shapes(a.shape[2:], b.shape[1:])
    out = np.empty(shape) if out is None else out
    term = np.empty(shape[1:])
    for i in range(a.shape[0]):
        np.multiply(a[i, 0], b[0], out=out[i])
        for j in range(1, a.shape[1]):
            np.multiply(a[i, j], b[j], out=term)
            out[i] += term
    return out


def quaternion_to_matrix_components(w: FloatArray, x: FloatArray, y: FloatArray, z: FloatArray) -> FloatArray:
    """:func:`quaternion_to_matrix` of quaternions given as four component rows (frames,), normalised
    here -> (3, 3, frames)."""
    size = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / size, x / size, y / size, z / size
    out = np.empty((3, 3) + np.shape(w))
    out[0, 0] = 1 - 2 * (y * y + z * z)
    out[0, 1] = 2 * (x * y - w * z)
    out[0, 2] = 2 * (x * z + w * y)
    out[1, 0] = 2 * (x * y + w * z)
    out[1, 1] = 1 - 2 * (x * x + z * z)
    out[1, 2] = 2 * (y * z - w * x)
    out[2, 0] = 2 * (x * z - w * y)
    out[2, 1] = 2 * (y * z + w * x)
    out[2, 2] = 1 - 2 * (x * x + y * y)
    return out


def rotation_between_components(from_vectors: FloatArray, to_vectors: FloatArray) -> FloatArray:
    """:func:`rotation_between` of (3, frames) vectors laid out component first -> (3, 3, frames)."""
    a = np.asarray(from_vectors, dtype=np.float64)
    b = np.asarray(to_vectors, dtype=np.float64)
    na, nb = np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]), np.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2])
    valid = (na > 1e-12) & (nb > 1e-12)
    a = a / np.where(na > 1e-12, na, 1.0)
    b = b / np.where(nb > 1e-12, nb, 1.0)
    cross = np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
    w = 1.0 + (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])  # quaternion (1 + dot, cross): the half-way rotation
    opposite = w < 1e-10
    if np.any(opposite):  # about a perpendicular axis, as rotation_between picks it
        helper = np.where(np.abs(a[0]) < 0.9, np.array([[1.0], [0.0], [0.0]]), np.array([[0.0], [1.0], [0.0]]))
        perp = np.cross(a.T, helper.T).T
        with np.errstate(invalid="ignore"):  # zero vectors beside the opposite ones: those stay the identity
            perp /= np.linalg.norm(perp, axis=0, keepdims=True)
        cross = np.where(opposite, perp, cross)
        w = np.where(opposite, 0.0, w)
    one = ~valid
    return quaternion_to_matrix_components(
        np.where(one, 1.0, w), np.where(one, 0.0, cross[0]), np.where(one, 0.0, cross[1]), np.where(one, 0.0, cross[2])
    )


def rotation_between(from_vectors: FloatArray, to_vectors: FloatArray) -> FloatArray:
    """Smallest rotation taking each direction in ``from_vectors`` onto ``to_vectors``. (..., 3) -> (..., 3, 3).

    Zero-length inputs give the identity; opposite directions turn about an arbitrary perpendicular axis.
    """
    a = np.asarray(from_vectors, dtype=np.float64)
    b = np.asarray(to_vectors, dtype=np.float64)
    na = lengths(a)[..., None]
    nb = lengths(b)[..., None]
    valid = (na[..., 0] > 1e-12) & (nb[..., 0] > 1e-12)
    a = a / np.where(na > 1e-12, na, 1.0)
    b = b / np.where(nb > 1e-12, nb, 1.0)
    cross = _cross(a, b)
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    # quaternion (1 + dot, cross) normalised is the half-way rotation
    w = 1.0 + dot
    opposite = w < 1e-10
    if np.any(opposite):
        helper = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        perp = np.cross(a, helper)
        with np.errstate(invalid="ignore"):  # zero vectors beside the opposite ones: those stay the identity
            perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
        cross = np.where(opposite[..., None], perp, cross)
        w = np.where(opposite, 0.0, w)
    q = np.concatenate([w[..., None], cross], axis=-1)
    q = np.where(valid[..., None], q, np.array([1.0, 0.0, 0.0, 0.0]))
    return quaternion_to_matrix(q)


def axis_angle_to_matrix(axes: FloatArray, angles: FloatArray) -> FloatArray:
    """Rodrigues: unit ``axes`` (..., 3) and ``angles`` (...,) in radians -> (..., 3, 3)."""
    axes = np.asarray(axes, dtype=np.float64)
    half = 0.5 * np.asarray(angles, dtype=np.float64)
    q = np.concatenate([np.cos(half)[..., None], axes * np.sin(half)[..., None]], axis=-1)
    return quaternion_to_matrix(q)
