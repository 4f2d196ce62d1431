import numpy as np

from recipes.plots import seed_band

nan = np.nan


def test_a_seed_band_draws_only_the_cycles_every_seed_tested():
    # seed 0 tests every cycle, seed 1 every 2nd: a mean over whoever tested would zigzag
    # between seed 0 alone (0.1) and the two together (0.5)
    x = np.array([1.0, 2.0, 3.0, 4.0])
    data = np.array([[0.1, 0.1, 0.1, 0.1], [nan, 0.9, nan, 0.9]])
    points, mean, low, high = seed_band(x, data)
    np.testing.assert_array_equal(points, [2.0, 4.0])
    np.testing.assert_allclose(mean, [0.5, 0.5])
    np.testing.assert_allclose(low, [0.3, 0.3])
    np.testing.assert_allclose(high, [0.7, 0.7])


def test_a_seed_band_of_seeds_sharing_no_tested_cycle_averages_whoever_tested():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    data = np.array([[0.2, nan, nan, nan], [nan, nan, 0.6, nan]])
    points, mean, _, _ = seed_band(x, data)
    np.testing.assert_array_equal(points, [1.0, 3.0])  # the untested cycles 2 and 4 are left out
    np.testing.assert_allclose(mean, [0.2, 0.6])
