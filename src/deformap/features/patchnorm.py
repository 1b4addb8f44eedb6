"""The weight-free descriptor: a patch-normalised, down-sampled grey image, after SeqSLAM.

The idea is SeqSLAM's (M. Milford and G. Wyeth, "SeqSLAM: Visual route-based navigation for
sunny summer days and stormy winter nights", ICRA 2012): shrink each image to a thumbnail (64x32
pixels is SeqSLAM's usual size on Nordland), then normalise every small patch (8x8 pixels) to
zero mean and unit variance, so that a global change of light or season shifts each patch's level
and contrast but not the descriptor. Needs no model and runs anywhere.

Steps for an (H, W) or (H, W, 3) uint8 image:
1. grey = 0.299 R + 0.587 G + 0.114 B (ITU-R BT.601, as Pillow's "L" mode);
2. area down-sampling to (height, width): each thumbnail pixel is the mean of the source pixels
   it covers, fractional coverage weighted (an exact box filter, also for non-integer ratios);
3. each ``patch`` x ``patch`` block becomes ``(x - mean) / std`` (population std); a flat block
   (std below 1e-6 grey levels, e.g. inside a tunnel) becomes zeros rather than amplified noise;
4. the flattened thumbnail is scaled to unit L2 norm (an all-flat image stays all zeros). Then
   the squared L2 distance of two descriptors is ``2 - 2 cos``, so retrieval by L2 (what the
   pipeline uses) ranks by cosine similarity of the patch-normalised thumbnails. Without this step
   images with many flat patches (tunnels, night) have short vectors and come out near every query:
   on Nordland winter->summer, recall@1 was 0.037 with the fixed 1/sqrt(D) scale and 0.128 with
   unit norm (benchmarks/nordland_retrieval.py and docs/features.md).

Pure computation (numpy, no I/O); every function works on a batch of images at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

FLAT_STD = 1e-6
"""A patch whose grey-level standard deviation is below this is flat and maps to zeros."""
_LUMA = np.array([0.299, 0.587, 0.114])


@dataclass(frozen=True)
class PatchNormSpec:
    """Parameters of the descriptor: thumbnail ``width`` x ``height`` pixels, ``patch`` pixels square."""

    width: int = 64
    height: int = 32
    patch: int = 8

    def __post_init__(self) -> None:
        for name in ("width", "height", "patch"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InputError(f"patch-normalised descriptor: {name} must be a positive integer, got {value!r}")
        if self.patch < 2:
            raise InputError(f"patch-normalised descriptor: patch must be at least 2 pixels, got {self.patch}")
        if self.width % self.patch or self.height % self.patch:
            raise InputError(
                f"patch-normalised descriptor: size {self.width}x{self.height} is not a multiple of the patch {self.patch}"
            )

    @property
    def dim(self) -> int:
        """Descriptor dimension, ``width * height``."""
        return self.width * self.height

    @property
    def model_id(self) -> str:
        """A name that identifies the descriptor exactly (used as the cache's model id)."""
        return f"patchnorm-{self.width}x{self.height}-p{self.patch}-v2"

    def record(self) -> dict[str, Any]:
        """JSON-ready description of the descriptor, recorded in every output."""
        return {
            "kind": "patchnorm",
            "model_id": self.model_id,
            "layer": "patchnorm",
            "width": self.width,
            "height": self.height,
            "patch": self.patch,
            "dim": self.dim,
            "reference": "Milford & Wyeth, SeqSLAM, ICRA 2012 (patch-normalised thumbnails)",
            "normalisation": "unit L2 norm",
        }


def to_gray(images: NDArray[Any]) -> NDArray[np.float64]:
    """(N, H, W) grey levels from (N, H, W) grey or (N, H, W, 3) RGB images (same value range)."""
    arr = np.asarray(images, dtype=np.float64)
    if arr.ndim == 4 and arr.shape[-1] == 3:
        return arr @ _LUMA
    if arr.ndim == 3:
        return arr
    raise InputError(f"images: expected shape (N, H, W) or (N, H, W, 3), got {arr.shape}")


def area_weights(source: int, target: int) -> NDArray[np.float64]:
    """(target, source) matrix whose row i averages the source pixels that target pixel i covers.

    Target pixel i spans source coordinates ``[i s, (i + 1) s)`` with ``s = source / target``;
    each source pixel j ``[j, j + 1)`` is weighted by its overlap with that span, over ``s``.
    Rows sum to 1. Up-sampling (target > source) is allowed and repeats pixels.
    """
    scale = source / target
    lo = np.arange(target)[:, None] * scale
    hi = lo + scale
    j = np.arange(source)[None, :]
    overlap = np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None)
    return overlap / scale


def area_resize(images: NDArray[np.float64], height: int, width: int) -> NDArray[np.float64]:
    """(N, height, width) box-filtered down-samples of (N, H, W) images."""
    if images.shape[1:] == (height, width):
        return images  # the weights would be the identity
    rows = area_weights(images.shape[1], height)
    cols = area_weights(images.shape[2], width)
    return np.einsum("hH,nHW,wW->nhw", rows, images, cols, optimize=True)


def patch_normalise(images: NDArray[np.float64], patch: int) -> NDArray[np.float64]:
    """Each ``patch`` x ``patch`` block of (N, h, w) images to zero mean and unit variance (flat -> 0)."""
    n, h, w = images.shape
    if h % patch or w % patch:
        raise InputError(f"patch_normalise: image size {w}x{h} is not a multiple of the patch {patch}")
    blocks = images.reshape(n, h // patch, patch, w // patch, patch)
    mean = blocks.mean(axis=(2, 4), keepdims=True)
    std = blocks.std(axis=(2, 4), keepdims=True)
    flat = std < FLAT_STD
    out = np.where(flat, 0.0, (blocks - mean) / np.where(flat, 1.0, std))
    return out.reshape(n, h, w)


def patchnorm_descriptors(images: NDArray[Any], spec: PatchNormSpec = PatchNormSpec()) -> NDArray[np.float32]:
    """(N, width*height) float32 descriptors of N same-sized images ((N, H, W) grey or (N, H, W, 3) RGB).

    Row-major flattening of the thumbnail (row 0 first). See the module docstring for the steps.
    """
    grey = to_gray(images)
    if grey.shape[0] == 0:
        return np.zeros((0, spec.dim), dtype=np.float32)
    thumbs = area_resize(grey, spec.height, spec.width)
    normed = patch_normalise(thumbs, spec.patch)
    flat = normed.reshape(normed.shape[0], -1)
    norm = np.linalg.norm(flat, axis=1, keepdims=True)
    return (flat / np.where(norm > 0, norm, 1.0)).astype(np.float32)


class PatchNormExtractor:
    """The weight-free descriptor behind the extractor interface of :mod:`deformap.features.extract`."""

    def __init__(self, spec: PatchNormSpec = PatchNormSpec()) -> None:
        self.spec = spec
        self.model_id = spec.model_id
        self.layer = "patchnorm"
        self.dim: int | None = spec.dim

    def record(self) -> dict[str, Any]:
        return self.spec.record()

    def compute(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """(len(images), dim) descriptors of (H, W, 3) uint8 images of any sizes.

        Images of the same size are stacked and described in one vectorised call.
        """
        out = np.zeros((len(images), self.spec.dim), dtype=np.float32)
        by_shape: dict[tuple[int, ...], list[int]] = {}
        for i, img in enumerate(images):
            by_shape.setdefault(img.shape, []).append(i)
        for idx in by_shape.values():
            out[idx] = patchnorm_descriptors(np.stack([images[i] for i in idx]), self.spec)
        return out
