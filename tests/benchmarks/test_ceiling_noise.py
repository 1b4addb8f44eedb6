"""benchmarks/ceiling_noise.py: its odometry redraw and its counts of maps the ceiling leaves worse."""

from __future__ import annotations

import numpy as np

from deformap.geometry import se2
from deformap.maps import Map
from deformap.odometry import OdometryNoise

def test_the_counts_of_maps_worse_than_dead_reckoning_overall_and_among_the_luckiest_third(benchmark_script) -> None:
    summarise = benchmark_script("ceiling_noise").summarise
    # Hand-checked: six maps, dead reckoning 10..60 m; the ceiling is worse by more than 1 m on
    # the 10 m map (12.5) and the 40 m map (41.5), by exactly 1 m on the 20 m map (not counted).
    # The luckiest third is dead reckoning <= 26.67 m (the 1/3 quantile): the 10 and 20 m maps.
    rows = [{"dead_reckoning": d, "ceiling": c}
            for d, c in ((10.0, 12.5), (20.0, 21.0), (30.0, 5.0), (40.0, 41.5), (50.0, 20.0), (60.0, 30.0))]
    s = summarise(rows)
    assert (s["maps"], s["worse_by_1m"], s["share_worse"]) == (6, 2, 0.333)
    assert (s["lucky_third_maps"], s["lucky_third_worse_by_1m"], s["rest_worse_by_1m"]) == (2, 1, 1)
    assert s["mean_dead_reckoning_m"] == 35.0 and s["mean_ceiling_m"] == 21.67
    assert summarise([]) == {"maps": 0}


def test_a_redraw_keeps_the_ground_truth_and_draws_odometry_of_the_noise_models_size(benchmark_script) -> None:
    # A 2,001-pose straight drive of 1 m steps: the redrawn odometry's error against the true
    # steps, divided by the model's sigma, has unit spread on every axis; the poses are its dead
    # reckoning from the origin, the ground truth is the one given.
    truth = np.column_stack([np.arange(2001.0), np.zeros(2001), np.zeros(2001)])
    steps = se2.relative_motions(truth)
    m = Map.from_odometry("a", steps, np.tile(np.eye(3) * 1e-4, (2000, 1, 1)), np.zeros((2001, 4), np.float32),
                          ground_truth=truth)
    noise = OdometryNoise()
    fresh = benchmark_script("ceiling_noise").redraw({"a": m}, np.random.default_rng(3), noise)["a"]
    assert np.array_equal(fresh.ground_truth, truth)
    error = (fresh.odometry - steps) / noise.sigmas(steps)
    assert np.allclose(error.std(axis=0), 1.0, atol=0.06)
    assert np.allclose(fresh.poses, se2.integrate(fresh.odometry))
    assert not np.allclose(fresh.poses, truth, atol=1.0)
