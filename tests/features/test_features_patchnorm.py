"""The weight-free descriptor: hand-checked values, invariances, shapes and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.errors import InputError
from deformap.features.patchnorm import (
    PatchNormExtractor,
    PatchNormSpec,
    area_weights,
    patch_normalise,
    patchnorm_descriptors,
)

# 4x4 grey image: rows 0-1 average to [1, 3, 5, 5], rows 2-3 to [3, 1, 5, 5]
TINY = np.array([[0, 2, 4, 4], [2, 4, 6, 6], [3, 1, 5, 5], [3, 1, 5, 5]], dtype=np.uint8)
TINY_SPEC = PatchNormSpec(width=4, height=2, patch=2)
# by hand: thumbnail [[1, 3, 5, 5], [3, 1, 5, 5]]; left 2x2 block mean 2, std 1 -> [[-1, 1], [1, -1]];
# right block flat -> zeros; flattened row-major, then unit norm (the vector's norm is 2)
TINY_EXPECTED = np.array([-1, 1, 0, 0, 1, -1, 0, 0], dtype=np.float32) / 2


def test_tiny_image_by_hand() -> None:
    out = patchnorm_descriptors(TINY[None], TINY_SPEC)
    assert out.shape == (1, 8) and out.dtype == np.float32
    np.testing.assert_allclose(out[0], TINY_EXPECTED, atol=1e-7)


def test_rgb_with_equal_channels_matches_grey() -> None:
    rgb = np.repeat(TINY[None, :, :, None], 3, axis=3)
    np.testing.assert_allclose(patchnorm_descriptors(rgb, TINY_SPEC)[0], TINY_EXPECTED, atol=1e-7)


def test_luma_weights_are_bt601() -> None:
    # a pure-red 4x4 image with one brighter column pair: grey = 0.299 * R
    img = np.zeros((1, 2, 2, 3))
    img[0, :, 0, 0] = 100.0
    out = patchnorm_descriptors(img, PatchNormSpec(width=2, height=2, patch=2))
    # grey [[29.9, 0], [29.9, 0]]: mean 14.95, std 14.95 -> [[1, -1], [1, -1]], norm 2
    np.testing.assert_allclose(out[0], [0.5, -0.5, 0.5, -0.5], atol=1e-6)


def test_area_weights_by_hand() -> None:
    np.testing.assert_allclose(area_weights(4, 2), [[0.5, 0.5, 0, 0], [0, 0, 0.5, 0.5]])
    np.testing.assert_allclose(area_weights(3, 2), [[2 / 3, 1 / 3, 0], [0, 1 / 3, 2 / 3]])
    np.testing.assert_allclose(area_weights(2, 4), [[1, 0], [1, 0], [0, 1], [0, 1]])


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 40), st.integers(1, 20))
def test_area_weights_rows_sum_to_one(source: int, target: int) -> None:
    np.testing.assert_allclose(area_weights(source, target).sum(axis=1), 1.0)


def test_invariant_to_brightness_and_contrast_per_patch() -> None:
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (1, 32, 64))
    changed = img.copy()
    # a different gain and offset in each 8x8 patch of the 64x32 thumbnail (no resizing here)
    gain = np.kron(rng.uniform(0.3, 3.0, (4, 8)), np.ones((8, 8)))
    offset = np.kron(rng.uniform(-50, 50, (4, 8)), np.ones((8, 8)))
    changed[0] = img[0] * gain + offset
    a, b = patchnorm_descriptors(img), patchnorm_descriptors(changed)
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_unit_norm_and_l2_is_patch_correlation() -> None:
    rng = np.random.default_rng(1)
    imgs = rng.uniform(0, 255, (2, 64, 128))
    d = patchnorm_descriptors(imgs)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-5)
    z = d.reshape(2, 4, 8, 8, 8).transpose(0, 1, 3, 2, 4).reshape(2, 32, 64)  # per-patch vectors
    corr = (z[0] * z[1]).sum(axis=1) / np.sqrt((z[0] ** 2).sum(axis=1) * (z[1] ** 2).sum(axis=1))
    np.testing.assert_allclose(np.sum((d[0] - d[1]) ** 2), 2 - 2 * corr.mean(), atol=1e-5)


def test_flat_patches_are_zero() -> None:
    out = patch_normalise(np.full((1, 4, 4), 9.0), 2)
    assert np.array_equal(out, np.zeros((1, 4, 4)))
    assert np.array_equal(patchnorm_descriptors(np.full((1, 4, 4), 9.0), TINY_SPEC), np.zeros((1, 8)))


def test_extractor_handles_mixed_sizes_like_separate_calls() -> None:
    rng = np.random.default_rng(2)
    a = rng.integers(0, 256, (40, 80, 3), dtype=np.uint8)
    b = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    c = rng.integers(0, 256, (40, 80, 3), dtype=np.uint8)
    ext = PatchNormExtractor()
    out = ext.compute([a, b, c])
    assert out.shape == (3, 2048)
    np.testing.assert_allclose(out[1], patchnorm_descriptors(b[None])[0], atol=1e-6)
    np.testing.assert_allclose(out[[0, 2]], patchnorm_descriptors(np.stack([a, c])), atol=1e-6)
    assert ext.record()["model_id"] == "patchnorm-64x32-p8-v2"


@pytest.mark.parametrize("kwargs", [{"width": 60}, {"patch": 1}, {"height": 0}, {"patch": 5}])
def test_bad_specs_raise(kwargs: dict[str, int]) -> None:
    with pytest.raises(InputError):
        PatchNormSpec(**kwargs)


def test_bad_image_shape_raises() -> None:
    with pytest.raises(InputError, match="expected shape"):
        patchnorm_descriptors(np.zeros((4, 4)))
