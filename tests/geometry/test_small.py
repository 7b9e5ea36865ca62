"""The fast 3x3 kernels give numpy's results bit for bit (the simulation's trajectories depend on it)."""

import numpy as np

from kinefuse.geometry import small


def test_the_small_kernels_equal_numpy_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.normal(size=(3, 3))
        spd = a @ a.T + 1e-4 * np.eye(3)
        b = rng.normal(size=3)
        assert np.array_equal(small.inv(spd), np.linalg.inv(spd))
        assert np.array_equal(small.solve(spd, b), np.linalg.solve(spd, b))
        for x, y in zip(small.svd(a), np.linalg.svd(a), strict=True):
            assert np.array_equal(x, y)
        assert small.det(a) == np.linalg.det(a)
        lo, hi = -np.abs(b), np.abs(b) * 0.5
        x = rng.normal(size=3)
        assert np.array_equal(small.clip(x, lo, hi), np.clip(x, lo, hi))
