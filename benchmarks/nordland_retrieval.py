"""Single-image retrieval on Nordland: winter queries against all summer references.

For each winter frame, the summer frames are ranked by L2 distance of the weight-free
(patch-normalised, SeqSLAM-style) descriptor; a query is correct at k when one of its k nearest
summer frames lies within ``tolerance`` frames of the same frame index (frames are aligned across
seasons). The primary tolerance is +-1 frame, which is the match radius D = 10 m under the
Nordland benchmark's 6 m frame spacing (deformap.experiment.nordland); 0 and +-5 frames are shown
beside it. Queries are the moving frames 17..3561 (the train stands still before and after).

    PYTHONPATH=src python benchmarks/nordland_retrieval.py [--data DIR] [--json out/nordland_retrieval.json]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from deformap.atomic import write_json
from deformap.experiment.nordland import END_FRAME, FIRST_FRAME
from deformap.features.patchnorm import PatchNormSpec, patchnorm_descriptors
from deformap.io.nordland import read_nordland
from deformap.experiment.sources import data_root

KS = (1, 5, 10)
TOLERANCES = (0, 1, 5)


def recall_at_k(query: np.ndarray, reference: np.ndarray, tolerances: tuple[int, ...], ks: tuple[int, ...],
                query_index: np.ndarray) -> dict[int, dict[int, float]]:
    """{tolerance: {k: recall}} for queries ``query`` whose true reference row is ``query_index``."""
    # squared L2 via the Gram matrix: (Q, R) at once, 3.5k x 3.5k fits easily
    d2 = (query**2).sum(1)[:, None] - 2.0 * query @ reference.T + (reference**2).sum(1)[None, :]
    top = np.argsort(d2, axis=1)[:, : max(ks)]
    offset = np.abs(top - query_index[:, None])
    return {t: {k: float((offset[:, :k] <= t).any(axis=1).mean()) for k in ks} for t in tolerances}


def main() -> None:
    default_data = (data_root() or Path("no-shared-data")) / "nordland_64x32_summer_winter"
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=default_data)
    parser.add_argument("--json", type=Path, default=Path("out/nordland_retrieval.json"))
    args = parser.parse_args()

    data = read_nordland(args.data)
    frames = np.arange(FIRST_FRAME, END_FRAME)
    rows = []
    variants = [("patchnorm 64x32 p8 (default)", PatchNormSpec()), ("patchnorm 64x32 p16", PatchNormSpec(patch=16)),
                ("patchnorm 32x16 p4", PatchNormSpec(width=32, height=16, patch=4)),
                ("whole image normalised 64x32", PatchNormSpec(width=64, height=32, patch=32))]
    for label, spec in variants:
        start = time.perf_counter()
        winter = patchnorm_descriptors(data.winter[frames], spec).astype(np.float64)
        summer = patchnorm_descriptors(data.summer[frames], spec).astype(np.float64)
        seconds = time.perf_counter() - start
        recalls = recall_at_k(winter, summer, TOLERANCES, KS, np.arange(len(frames)))
        rows.append({"descriptor": label, "spec": spec.record(), "describe_seconds": seconds,
                     "recall": {str(t): {str(k): v for k, v in r.items()} for t, r in recalls.items()}})

    header = "| descriptor | tolerance | " + " | ".join(f"R@{k}" for k in KS) + " |"
    print(f"Nordland winter -> summer, {len(frames)} queries vs {len(frames)} references (single images)\n")
    print(header)
    print("|" + "---|" * (2 + len(KS)))
    for row in rows:
        for t in TOLERANCES:
            cells = " | ".join(f"{row['recall'][str(t)][str(k)]:.3f}" for k in KS)
            print(f"| {row['descriptor']} | +-{t} | {cells} |")
    write_json(args.json, {"queries": len(frames), "query_season": "winter", "reference_season": "summer",
                           "frames": [FIRST_FRAME, END_FRAME], "tolerances_frames": list(TOLERANCES),
                           "primary_tolerance_frames": 1, "ks": list(KS), "results": rows,
                           "config": None, "seed": None})
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
