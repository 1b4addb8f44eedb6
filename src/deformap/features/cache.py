"""The descriptor cache: one ``.npy`` file per (image content hash, model id, layer).

Layout: ``ROOT/<model id>/<layer>/<hash[:2]>/<hash>.npy``. The image is keyed by the SHA-256 of its
file bytes, so renaming or moving images keeps their entries, and editing an image misses. The
model id names the exact weights (their hash) and preprocessing, so a new model never reads an old
model's entries. Writes are atomic (temporary file + rename): an interrupted run leaves only whole
entries, and concurrent runs at worst write the same entry twice. An entry that cannot be read
(truncated, wrong dtype) counts as a miss and is rewritten.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.atomic import atomic_open

_SAFE = re.compile(r"[^A-Za-z0-9._-]")


def _path_component(part: str) -> str:
    """``part`` made safe as one folder name: other characters than letters, digits, '.', '_' and
    '-' become '_', and a name of dots only becomes '_'."""
    cleaned = _SAFE.sub("_", part)
    return cleaned if cleaned.strip(".") else "_"


class DescriptorCache:
    """Descriptors stored on disk under ``root`` (created on first write)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    def entry_path(self, image_hash: str, model_id: str, layer: str) -> Path:
        """Where the entry of an image (hex hash) for ``model_id`` and ``layer`` lives."""
        if not re.fullmatch(r"[0-9a-f]{8,}", image_hash):
            raise ValueError(f"image hash must be lower-case hex, got {image_hash!r}")
        return self.root / _path_component(model_id) / _path_component(layer) / image_hash[:2] / f"{image_hash}.npy"

    def get(self, image_hash: str, model_id: str, layer: str) -> NDArray[np.float32] | None:
        """The cached (D,) float32 descriptor, or None when absent or unreadable."""
        path = self.entry_path(image_hash, model_id, layer)
        try:
            value = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None
        if value.ndim != 1 or value.dtype != np.float32 or value.size == 0:
            return None
        return value

    def put(self, image_hash: str, model_id: str, layer: str, descriptor: NDArray[np.float32]) -> None:
        """Store one (D,) descriptor atomically."""
        path = self.entry_path(image_hash, model_id, layer)
        with atomic_open(path, "wb") as handle:
            np.save(handle, np.ascontiguousarray(descriptor, dtype=np.float32).reshape(-1), allow_pickle=False)
