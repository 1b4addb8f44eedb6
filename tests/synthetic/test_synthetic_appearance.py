"""Tests of the simulated appearance (descriptors) of poses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from deformap.errors import ConfigError
from deformap.synthetic.appearance import AppearanceModel, AppearanceParams

SMALL = AppearanceParams(descriptor_dim=256)


def _line(n: int = 400, step: float = 1.0, heading: float = 0.0, y: float = 0.0, x0: float = 0.0) -> np.ndarray:
    return np.column_stack([x0 + np.arange(n) * step, np.full(n, y), np.full(n, heading)])


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a.astype(np.float64) - b.astype(np.float64), axis=1)


@pytest.fixture(scope="module")
def model() -> AppearanceModel:
    # No repeated places here, so "different place" really means a different look.
    return AppearanceModel(dataclasses.replace(SMALL, alias_fraction=0.0), seed=7)


def test_shape_dtype_and_non_negative(model):
    d = model.describe(_line(50), 0, np.random.default_rng(0))
    assert d.shape == (50, 256)
    assert d.dtype == np.float32
    assert d.min() >= 0.0
    active = (d > 0).mean()
    assert 0.15 < active < 0.5  # sparse like ReLU fc6 activations


def test_default_descriptor_dim_is_4096():
    assert AppearanceParams().descriptor_dim == 4096


def test_same_seeds_same_descriptors_other_seed_differs():
    poses = _line(30)
    a = AppearanceModel(SMALL, seed=3).describe(poses, 1, np.random.default_rng(5))
    b = AppearanceModel(SMALL, seed=3).describe(poses, 1, np.random.default_rng(5))
    c = AppearanceModel(SMALL, seed=4).describe(poses, 1, np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_procedural_anywhere_and_independent_of_batch(model):
    far = _line(20, x0=-4321.0, y=5678.0)
    z_all = model.latent(np.concatenate([_line(20), far]), 2)
    np.testing.assert_allclose(z_all[20:], model.latent(far, 2))
    np.testing.assert_allclose(z_all[:1], model.latent(_line(1), 2))
    assert np.isfinite(z_all).all()


def test_nearby_poses_look_alike_and_places_decorrelate(model):
    poses = _line(600, y=37.0)
    d = model.describe(poses, 0, np.random.default_rng(1))
    near = _dist(d[:-2], d[2:]).mean()  # 2 m apart
    mid = _dist(d[:-10], d[10:]).mean()  # 10 m
    far = _dist(d[:-60], d[60:]).mean()  # 60 m
    assert near < mid < far
    assert near < 0.8 * far
    z = model.latent(poses, 0)
    corr = lambda lag: float(np.mean(np.sum(z[:-lag] * z[lag:], axis=1)) / np.mean(np.sum(z * z, axis=1)))  # noqa: E731
    assert corr(2) > 0.8
    assert corr(25) < 0.15  # decorrelated within 10-20 m, well before 25 m


def test_opposite_heading_looks_different_smoothly(model):
    poses = _line(300, y=-12.0)
    rng = np.random.default_rng(2)
    base = model.describe(poses, 0, rng)
    same = model.describe(poses, 0, rng)
    dists = []
    for turn in (0.2, 1.0, np.pi):
        turned = poses.copy()
        turned[:, 2] += turn
        dists.append(_dist(base, model.describe(turned, 0, rng)).mean())
    d_same = _dist(base, same).mean()  # only the image noise differs
    assert d_same < dists[0] < dists[1] < dists[2]


def test_season_changes_the_look_less_than_another_place(model):
    poses = _line(300, y=80.0)
    rng = np.random.default_rng(3)
    summer = model.describe(poses, 0, rng)
    summer_again = model.describe(poses, 0, rng)
    winter = model.describe(poses, 1, rng)
    elsewhere = model.describe(_line(300, y=480.0), 0, rng)
    d_noise = _dist(summer, summer_again).mean()
    d_season = _dist(summer, winter).mean()
    d_place = _dist(summer, elsewhere).mean()
    assert d_noise < d_season < d_place


def test_repeated_places_look_alike_across_the_campus():
    plain = AppearanceModel(dataclasses.replace(SMALL, alias_fraction=0.0, image_noise=0.0), seed=11)
    repeated = AppearanceModel(
        dataclasses.replace(SMALL, alias_fraction=1.0, alias_prototypes=1, alias_weight=1.0, image_noise=0.0), seed=11
    )
    here, there = _line(200), _line(200, y=700.0, x0=300.0)
    rng = np.random.default_rng(0)
    d_plain = _dist(plain.describe(here, 0, rng), plain.describe(there, 0, rng)).mean()
    d_repeated = _dist(repeated.describe(here, 0, rng), repeated.describe(there, 0, rng)).mean()
    assert d_repeated < 0.05 * d_plain  # one shared prototype everywhere: distant places identical


def test_some_default_places_are_repeated():
    m = AppearanceModel(AppearanceParams(descriptor_dim=64), seed=0)
    poses = np.column_stack([np.random.default_rng(0).uniform(0, 1000, (3000, 2)), np.zeros(3000)])
    z = m.latent(poses, 0)
    twins = z @ z[0] / np.linalg.norm(z, axis=1)
    z_norm = z / np.linalg.norm(z, axis=1, keepdims=True)
    sim = z_norm[:300] @ z_norm.T
    np.fill_diagonal(sim[:, :300], 0.0)
    dist = np.linalg.norm(poses[:300, None, :2] - poses[None, :, :2], axis=2)
    # Some pairs of places hundreds of metres apart look almost the same; most do not.
    assert ((sim > 0.9) & (dist > 100)).any()
    assert ((sim > 0.9) & (dist > 100)).mean() < 0.05
    assert np.isfinite(twins).all()


def test_bad_input_raises(model):
    with pytest.raises(ConfigError):
        model.describe(np.zeros((3, 2)), 0, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        model.describe(np.full((2, 3), np.nan), 0, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        AppearanceParams(descriptor_dim=0)
    with pytest.raises(ConfigError):
        AppearanceParams(season_change=1.5)
    with pytest.raises(ConfigError):
        AppearanceModel("not params", seed=0)  # type: ignore[arg-type]
