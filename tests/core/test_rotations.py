"""Rotation conversions: every Euler order and quaternions, round trips and continuity."""

import numpy as np
import pytest

from eld_blender.core.rotations import (
    EULER_ORDERS,
    _cross,
    axis_rotation,
    euler_to_matrix,
    finite_points,
    lengths,
    matmul3,
    matmul_components,
    matrix_to_euler,
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_between,
    rotation_between_components,
    squared_lengths,
)

RNG = np.random.default_rng(7)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_order_applies_the_first_letter_first(order):
    angles = RNG.uniform(-np.pi, np.pi, size=(50, 3))
    expected = np.eye(3)
    expected = np.broadcast_to(expected, (50, 3, 3))
    for letter in order:  # Blender: "XYZ" -> R = Rz @ Ry @ Rx
        axis = "XYZ".index(letter)
        expected = axis_rotation(axis, angles[:, axis]) @ expected
    np.testing.assert_allclose(euler_to_matrix(angles, order), expected, atol=1e-12)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_matrix_to_euler_round_trips(order):
    angles = RNG.uniform(-np.pi, np.pi, size=(500, 3))
    matrices = euler_to_matrix(angles, order)
    back = matrix_to_euler(matrices, order)
    np.testing.assert_allclose(euler_to_matrix(back, order), matrices, atol=1e-9)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_with_reference_follows_the_reference_across_turns(order):
    # a smooth curve that winds past +-180 degrees and beyond 360
    t = np.linspace(0, 1, 400)
    angles = np.stack([4 * np.pi * t, 0.3 * np.sin(6 * t), 2.5 * np.pi * t - 1.0], -1)
    matrices = euler_to_matrix(angles, order)
    back = matrix_to_euler(matrices, order, reference=angles + 0.05)
    np.testing.assert_allclose(back, angles, atol=1e-9)
    assert np.abs(np.diff(back, axis=0)).max() < 0.1  # no flips between frames


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_gimbal_lock_follows_the_reference(order):
    """Through gimbal lock the first and last angle trade off: the reference decides, no spike."""
    i, j, k = ("XYZ".index(c) for c in order)
    t = np.linspace(-1, 1, 41)
    angles = np.zeros((41, 3))
    angles[:, i] = 0.7 + 0.2 * t
    angles[:, j] = np.pi / 2  # locked in every frame
    angles[:, k] = 0.2 - 0.1 * t
    matrices = euler_to_matrix(angles, order)
    back = matrix_to_euler(matrices, order, reference=angles)
    np.testing.assert_allclose(euler_to_matrix(back, order), matrices, atol=1e-9)
    np.testing.assert_allclose(back[:, i], angles[:, i], atol=1e-9)
    assert np.abs(np.diff(back, axis=0)).max() < 0.05


def test_quaternions_round_trip_and_keep_the_reference_hemisphere():
    q = RNG.standard_normal((300, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    m = quaternion_to_matrix(q)
    back = matrix_to_quaternion(m, reference=q)
    np.testing.assert_allclose(back, q, atol=1e-9)
    assert (matrix_to_quaternion(m)[:, 0] >= 0).all()


def test_rotation_between_aims_directions_including_opposite_ones():
    a = RNG.standard_normal((200, 3))
    b = RNG.standard_normal((200, 3))
    b[0] = -a[0]
    r = rotation_between(a, b)
    aimed = np.einsum("fij,fj->fi", r, a / np.linalg.norm(a, axis=1, keepdims=True))
    np.testing.assert_allclose(aimed, b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-9)
    np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)


def test_matmul3_is_the_stacked_product_for_every_shape_the_solver_uses():
    """(frames, 3, 3) @ (frames, 3, 3), @ (frames, 3, k), (frames, 3, k) @ (frames, k, 3), broadcast
    and into ``out``: numpy's product to float64 rounding."""
    frames = 1000
    a, b = RNG.normal(size=(frames, 3, 3)), RNG.normal(size=(frames, 3, 3))
    np.testing.assert_allclose(matmul3(a, b), a @ b, rtol=0, atol=1e-12)
    points = RNG.normal(size=(frames, 3, 4))
    np.testing.assert_allclose(matmul3(a, points), a @ points, rtol=0, atol=1e-12)
    np.testing.assert_allclose(matmul3(np.swapaxes(points, 1, 2), b), np.swapaxes(points, 1, 2) @ b, atol=1e-12)
    np.testing.assert_allclose(matmul3(a[0], b), a[0] @ b, rtol=0, atol=1e-12)
    out = np.empty((frames, 3, 3))
    assert matmul3(a, b.astype(np.float32), out=out) is out
    np.testing.assert_allclose(out, a @ b.astype(np.float64).astype(np.float32), rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="cannot multiply"):
        matmul3(points, b)


def test_matmul_components_is_the_stacked_product_laid_out_component_first():
    """(3, 3, frames) @ (3, 3, frames), @ (3, k, frames), @ (3, frames) vectors, a fixed matrix
    broadcast on either side, and into ``out``: numpy's product of the (frames, 3, 3) stacks."""
    frames = 1000
    a, b = RNG.normal(size=(frames, 3, 3)), RNG.normal(size=(frames, 3, 3))
    first = np.transpose(a, (1, 2, 0))  # a view: the products read strided rows as well
    np.testing.assert_allclose(
        np.transpose(matmul_components(first, np.transpose(b, (1, 2, 0))), (2, 0, 1)), a @ b, rtol=0, atol=1e-12
    )
    points = RNG.normal(size=(frames, 3, 4))
    np.testing.assert_allclose(
        np.transpose(matmul_components(first, np.transpose(points, (1, 2, 0))), (2, 0, 1)), a @ points, atol=1e-12
    )
    vectors = RNG.normal(size=(frames, 3))
    np.testing.assert_allclose(matmul_components(first, vectors.T).T, np.einsum("fij,fj->fi", a, vectors), atol=1e-12)
    fixed = RNG.normal(size=(3, 3))
    np.testing.assert_allclose(
        np.transpose(matmul_components(first, fixed[:, :, None]), (2, 0, 1)), a @ fixed, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        np.transpose(matmul_components(fixed[:, :, None], first), (2, 0, 1)), fixed @ a, rtol=0, atol=1e-12
    )
    out = np.empty((3, 3, frames))
    assert matmul_components(first, np.transpose(b, (1, 2, 0)), out=out) is out
    with pytest.raises(ValueError, match="cannot multiply"):
        matmul_components(first, vectors[:, :2].T)


def test_rotation_between_laid_out_component_first_is_rotation_between():
    """The solver's component-first copy gives the same rotations, opposite and zero vectors included."""
    a, b = RNG.normal(size=(2, 200, 3))
    a[:3], b[3:6] = 0.0, 0.0  # zero length: the identity
    b[6:9] = -2.0 * a[6:9]  # opposite: about a perpendicular axis
    a[9], b[9] = [0.95, 0.1, 0.0], [-0.95, -0.1, 0.0]  # opposite, the other helper axis
    np.testing.assert_allclose(
        np.transpose(rotation_between_components(a.T, b.T), (2, 0, 1)), rotation_between(a, b), rtol=0, atol=1e-12
    )


def test_the_component_wise_vector_helpers_give_numpys_numbers():
    """The 3-vector helpers the hot paths use are numpy's own results, bit for bit where the sums
    run in numpy's order (cross products, squared lengths), and to rounding for the square root."""
    a, b = RNG.normal(size=(2, 40, 7, 3)) * 30.0
    assert np.array_equal(_cross(a, b), np.cross(a, b))
    assert np.array_equal(squared_lengths(a), np.sum(a**2, axis=-1))
    a[0, 1, 2], a[3, 4, 0], a[5, 6, 1] = np.nan, np.inf, -np.inf
    assert np.array_equal(finite_points(a), np.all(np.isfinite(a), axis=-1)) and finite_points(a).sum() == 277
    np.testing.assert_allclose(lengths(a), np.linalg.norm(a, axis=-1), rtol=1e-15, atol=0)
    assert _cross(a[0, 0], b[0, 0]).shape == (3,) and squared_lengths(a[0, 0]).shape == ()


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_one_matrix_converts_as_a_stack_of_them_does_locked_or_not(order):
    """A single (3, 3) matrix (a 0-d stack) gives the stack's answer, at gimbal lock too."""
    j = "XYZ".index(order[1])
    angles = RNG.uniform(-1.0, 1.0, size=(2, 3))
    angles[1, j] = np.pi / 2  # the second one locked
    matrices = euler_to_matrix(angles, order)
    for k in range(2):
        for reference in (None, angles[k]):
            one = matrix_to_euler(matrices[k], order, reference)
            stacked = matrix_to_euler(matrices[k : k + 1], order, None if reference is None else reference[None])
            assert one.shape == (3,)
            np.testing.assert_array_equal(one, stacked[0])
            np.testing.assert_allclose(euler_to_matrix(one, order), matrices[k], atol=1e-9)
