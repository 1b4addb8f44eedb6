"""The Nordland railway thumbnails (``nordland_64x32_summer_winter``, see its PROVENANCE.md): 3,576
frame-aligned 64x32 grey images per season in one ``.npz``, ``summer[k]`` and ``winter[k]``
showing the same place, with the original frame numbers.

Reading only; the synthetic track geometry and the map-matching tasks built from it are
:mod:`deformap.experiment.nordland`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

DATA_FILE = "nordland_64x32_gray.npz"
DATASET = "nordland_64x32_summer_winter"


@dataclass(frozen=True, eq=False)
class NordlandData:
    """The two seasons' thumbnails: ``summer``/``winter`` (N, 32, 64) uint8, ``frames`` (N,) frame numbers."""

    summer: NDArray[np.uint8]
    winter: NDArray[np.uint8]
    frames: NDArray[np.int64]


def read_nordland(data_dir: str | Path) -> NordlandData:
    """Read ``data_dir/nordland_64x32_gray.npz`` (InputError naming the file when absent or malformed)."""
    path = Path(data_dir) / DATA_FILE
    if not path.is_file():
        raise InputError(f"{path}: Nordland data not found (expected the {DATASET} folder)")
    try:
        with np.load(path, allow_pickle=False) as archive:
            summer, winter, frames = archive["summer"], archive["winter"], archive["frame"]
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a readable Nordland archive ({type(exc).__name__}: {exc})") from None
    if summer.shape != winter.shape or summer.ndim != 3 or frames.shape != (summer.shape[0],):
        raise InputError(f"{path}: summer {summer.shape}, winter {winter.shape}, frame {frames.shape} do not align")
    return NordlandData(summer=summer, winter=winter, frames=frames.astype(np.int64))
