"""Roll-pitch-yaw to axis-angle against independent constructions."""

import numpy as np

from stvla_client.rotation import euler_to_axangle, euler_to_matrix, matrix_to_axangle


def rodrigues(v):
    angle = np.linalg.norm(v)
    if angle == 0:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def test_single_axes():
    assert np.allclose(euler_to_axangle(0.3, 0, 0), [0.3, 0, 0])
    assert np.allclose(euler_to_axangle(0, -0.2, 0), [0, -0.2, 0])
    assert np.allclose(euler_to_axangle(0, 0, 1.0), [0, 0, 1.0])
    assert np.allclose(euler_to_axangle(0, 0, 0), [0, 0, 0])


def test_round_trip_random():
    rng = np.random.default_rng(1)
    for _ in range(200):
        r, p, y = rng.uniform(-np.pi, np.pi, 3) * np.array([1, 0.49, 1])
        m = euler_to_matrix(r, p, y)
        assert np.allclose(rodrigues(matrix_to_axangle(m)), m, atol=1e-9)


def test_near_pi():
    m = euler_to_matrix(np.pi, 0, 0)
    assert np.allclose(rodrigues(matrix_to_axangle(m)), m, atol=1e-6)
