"""Turning a list of images into descriptors: choose the extractor, read, cache, batch, report.

The orchestration behind ``deformap features``. An *extractor* is any object with ``model_id``,
``layer``, ``record()`` and ``compute(images) -> (n, D) float32`` for (H, W, 3) uint8 RGB images:
the weight-free :class:`~deformap.features.patchnorm.PatchNormExtractor` (the default), the PyTorch
:class:`~deformap.features.cnn.CnnExtractor` (``.pth`` weights) or the ONNX Runtime
:class:`~deformap.features.onnx_model.OnnxExtractor` (``.onnx``).

Each image file is read once and hashed; on a cache hit it is not decoded at all, so a re-run on
the same images costs one read and one hash per image. Unreadable images are collected over the
whole run and reported together by name (each good image's descriptor is cached on the way, so the
re-run after fixing or with ``skip_bad`` is cheap).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from deformap.errors import DeformapError, InputError
from deformap.features import images as image_io
from deformap.features.cache import DescriptorCache
from deformap.io.descriptors import DescriptorSet
from deformap.features.images import ImageReadError, ImageRef
from deformap.features.patchnorm import PatchNormExtractor, PatchNormSpec
from deformap.maps import Map

DEFAULT_BATCH = 32


class Extractor(Protocol):
    """What :func:`extract_descriptors` needs from a descriptor."""

    model_id: str
    layer: str

    def record(self) -> dict[str, Any]: ...

    def compute(self, images: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]: ...


ONNX_SUFFIXES = frozenset({".onnx"})
"""Model file endings run with ONNX Runtime."""
TORCH_SUFFIXES = frozenset({".pth", ".pt"})
"""Model file endings loaded as PyTorch weights."""


def make_extractor(
    model: str | os.PathLike[str] | None = None,
    layer: str | None = None,
    device: str = "auto",
    patchnorm: PatchNormSpec | None = None,
) -> Extractor:
    """The extractor for a ``--model`` file (None: the weight-free descriptor).

    ``.onnx`` files run with ONNX Runtime, ``.pth``/``.pt`` files are loaded as PyTorch weights, any
    other file (or a missing one) is an :class:`InputError` before either runtime is needed. ``layer``
    defaults to ``fc6`` for a model; the weight-free descriptor has no layers.
    """
    if model is None:
        if layer not in (None, "patchnorm"):
            raise InputError(f"--layer {layer}: layers need a CNN (--model FILE); the weight-free descriptor has none")
        return PatchNormExtractor(patchnorm or PatchNormSpec())
    if patchnorm is not None:
        raise InputError("--size/--patch set the weight-free descriptor; they do not apply with --model")
    suffix = Path(model).suffix.lower()
    if suffix not in ONNX_SUFFIXES | TORCH_SUFFIXES:
        raise InputError(f"--model {model}: not a model file ({', '.join(sorted(TORCH_SUFFIXES))} PyTorch weights "
                         f"or {', '.join(sorted(ONNX_SUFFIXES))} exported model expected)")
    if not Path(model).is_file():  # before the runtime check: a typo is the likelier mistake
        from deformap.features.cnn import ModelFileError

        raise ModelFileError(model, "no such file")
    if suffix in ONNX_SUFFIXES:
        from deformap.features.onnx_model import OnnxExtractor

        return OnnxExtractor(model, layer or "fc6", device)
    from deformap.features.cnn import CnnExtractor

    return CnnExtractor(model, layer or "fc6", device)


@dataclass(frozen=True, eq=False)
class ExtractionResult:
    """Descriptors of the readable images, in input order, and how they were obtained.

    Attributes:
        descriptors: (N, D) float32 for the N readable images.
        image_names: their names, in order.
        skipped: ``(name, reason)`` of each unreadable image (only with ``skip_bad``).
        cached: how many descriptors came from the cache; computed: how many were computed.
        seconds: wall-clock time of the extraction.
        extractor: the extractor's record (model id, layer, ...).
    """

    descriptors: NDArray[np.float32]
    image_names: tuple[str, ...]
    skipped: tuple[tuple[str, str], ...]
    cached: int
    computed: int
    seconds: float
    extractor: dict[str, Any]

    @property
    def dim(self) -> int:
        return int(self.descriptors.shape[1])

    def to_descriptor_set(self) -> DescriptorSet:
        return DescriptorSet(
            descriptors=self.descriptors,
            image_names=self.image_names,
            extractor=self.extractor,
            skipped=tuple({"name": n, "reason": r} for n, r in self.skipped),
        )


def _read_failure(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def extract_descriptors(
    refs: Sequence[ImageRef],
    extractor: Extractor,
    cache: DescriptorCache | None = None,
    batch: int = DEFAULT_BATCH,
    skip_bad: bool = False,
    progress: Callable[[int], None] | None = None,
) -> ExtractionResult:
    """One descriptor per image of ``refs``, in order.

    Args:
        refs: the images (see :func:`deformap.features.images.list_images`).
        extractor: what computes the descriptors.
        cache: where descriptors are looked up before and stored after computing (None: no cache).
        batch: images decoded and computed together (memory vs. speed; results do not depend on it).
        skip_bad: leave unreadable images out (recorded in ``skipped``) instead of failing.
        progress: called with the number of images finished after each batch.

    Raises:
        ImageReadError: some images cannot be read or decoded and ``skip_bad`` is False; the
            message names them (up to five, then a count).
    """
    if not isinstance(batch, int) or batch < 1:
        raise InputError(f"--batch: must be a positive integer, got {batch!r}")
    if not refs:
        raise InputError("no image to describe")
    start = time.perf_counter()
    rows: list[NDArray[np.float32] | None] = [None] * len(refs)
    failures: list[tuple[str, str]] = []
    cached = computed = 0
    for lo in range(0, len(refs), batch):
        chunk = range(lo, min(lo + batch, len(refs)))
        pending: list[tuple[int, str, NDArray[np.uint8]]] = []
        for i in chunk:
            ref = refs[i]
            try:
                data = image_io.read_bytes(ref)
            except OSError as exc:
                failures.append((ref.name, _read_failure(exc)))
                continue
            digest = image_io.content_hash(data)
            hit = cache.get(digest, extractor.model_id, extractor.layer) if cache is not None else None
            if hit is not None:
                rows[i] = hit
                cached += 1
                continue
            try:
                pending.append((i, digest, image_io.decode_image(data)))
            except ValueError as exc:
                failures.append((ref.name, str(exc)))
        if pending:
            values = extractor.compute([img for _, _, img in pending])
            for (i, digest, _), value in zip(pending, values):
                rows[i] = value
                if cache is not None:
                    cache.put(digest, extractor.model_id, extractor.layer, value)
            computed += len(pending)
        if progress is not None:
            progress(len(chunk))
    if failures and not skip_bad:
        raise ImageReadError(failures)
    kept = [i for i, row in enumerate(rows) if row is not None]
    if not kept:
        raise ImageReadError(failures)
    dims = {int(rows[i].shape[0]) for i in kept}  # type: ignore[union-attr]
    if len(dims) != 1:
        raise DeformapError(f"descriptor dimensions differ between images ({sorted(dims)}); clear the cache")
    descriptors = np.stack([rows[i] for i in kept]).astype(np.float32, copy=False)  # type: ignore[misc]
    record = extractor.record()
    record["dim"] = int(descriptors.shape[1])
    return ExtractionResult(
        descriptors=descriptors,
        image_names=tuple(refs[i].name for i in kept),
        skipped=tuple(failures),
        cached=cached,
        computed=computed,
        seconds=time.perf_counter() - start,
        extractor=record,
    )


def check_map_images(m: Map, names: Sequence[str]) -> None:
    """Check that ``names`` can be the images of ``m``'s poses, image i -> pose i.

    Raises:
        InputError: the image count differs from the pose count (both counts named), or the map
            already names its images and a name differs (compared by file name, folders ignored).
    """
    if len(names) != len(m):
        raise InputError(
            f"map '{m.name}' has {len(m)} poses but {len(names)} images were given "
            "(one image per pose, in pose order, is needed)"
        )
    if m.image_names is not None:
        for i, (ours, theirs) in enumerate(zip(names, m.image_names)):
            if Path(ours).name != Path(theirs).name:
                raise InputError(
                    f"map '{m.name}' pose {i} is image {theirs!r} but image {i} given is {ours!r} "
                    "(list the images in the map's order)"
                )


def attach_to_map(m: Map, result: ExtractionResult | DescriptorSet) -> Map:
    """``m`` with its descriptors (and image names) replaced by ``result``'s, image i -> pose i.

    The descriptor record goes to ``metadata["descriptor"]``. Raises as :func:`check_map_images`.
    """
    check_map_images(m, result.image_names)
    return m.replace(
        descriptors=result.descriptors,
        image_names=tuple(result.image_names),
        metadata={**m.metadata, "descriptor": result.extractor},
    )
