"""Two passes of KITTI sequence 00 as a user's own data: files for ``deformap import`` (docs/own-data.md).

KITTI odometry sequence 00 drives some streets twice. This script cuts two loop-less passes out of
its ground truth (``../shared/data/kitti_odometry_poses``):

- the *query*: frames 3250-3849 (the second time through the streets of frames 390-915),
- the *reference*: frames 300-999 (the first time through),

and writes, for each pass, what a user with a visual-odometry system would have:

- ``<pass>_est.txt`` + ``<pass>_est.times.txt``: a drifting odometry estimate in KITTI's format
  (12 numbers a line, camera frame; times in seconds). The motion between consecutive ground-truth
  poses gets the deformap odometry noise model of the default config (1 % of the distance in x and
  y, 0.01 rad per metre plus 1 % of the turn in heading, docs/design.md), drawn from ``--seed``, and
  is dead-reckoned from the pass's first ground-truth pose (also as ``<pass>_est.tum``, for evo);
- ``<pass>_gt.tum``: the ground truth of the pass as TUM (for ``--ground-truth`` and ``evo_ape``);
- ``<pass>_desc.npz``: image descriptors. The shared data holds KITTI's poses but not its images,
  so the descriptors are **simulated**: deformap's procedural appearance model
  (:func:`deformap.experiment.build.simulated_appearance`, the one the ``kitti`` benchmark uses),
  evaluated at each pass's ground-truth poses, the reference one season later than the query (as
  the benchmark does for two passes of one drive). They are named after KITTI's image files
  (``000123.png``), so ``deformap import`` pairs them with the poses by order; no image is read.

The two windows were chosen from the ground-truth geometry alone (the second pass's frames within
5 m and 45 deg of an earlier frame), before any matching was run.

Run: ``python examples/kitti_two_passes.py --out out/own-data [--seed 0]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from deformap.geometry import se2
from deformap.config import Config
from deformap.experiment.build import simulated_appearance
from deformap.io.descriptors import DescriptorSet, write_descriptors
from deformap.io.kitti import read_kitti, write_kitti, write_kitti_times
from deformap.io.tum import write_tum
from deformap.odometry import simulate_odometry

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "kitti_odometry_poses"
PASSES = {"query": (3250, 3850, 0), "reference": (300, 1000, 1)}
"""name -> (first frame, one past the last frame, appearance season)."""


def write_pass(out: Path, name: str, frames: tuple[int, int, int], poses: np.ndarray, times: np.ndarray,
               seed: int) -> None:
    """Write the estimate, ground truth and descriptors of one pass."""
    start, stop, season = frames
    gt = poses[start:stop]
    odo, _ = simulate_odometry(gt, Config().odometry, np.random.default_rng([seed, season]))
    estimate = se2.integrate(odo, start=gt[0])
    write_kitti(out / f"{name}_est.txt", estimate)
    write_kitti_times(out / f"{name}_est.times.txt", times[start:stop])
    write_tum(out / f"{name}_est.tum", estimate, times[start:stop])  # the same estimate, for evo_ape
    write_tum(out / f"{name}_gt.tum", gt, times[start:stop])
    describe = simulated_appearance(seed)
    desc = describe(gt, season, np.random.default_rng([seed, season, 1]))
    write_descriptors(out / f"{name}_desc.npz", DescriptorSet(
        descriptors=desc, image_names=tuple(f"{k:06d}.png" for k in range(start, stop)),
        extractor={"kind": "simulated", "model_id": f"deformap.synthetic.appearance seed {seed}",
                   "layer": "none", "season": season, "note": "simulated at the KITTI ground-truth poses"}))
    drift = float(np.linalg.norm(estimate[-1, :2] - gt[-1, :2]))
    print(f"{name}: frames {start}-{stop - 1}, {stop - start} poses, {se2.travel_distance(gt)[-1]:.0f} m, "
          f"end-point drift of the estimate {drift:.1f} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/own-data"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--data", type=Path, default=DATA, help="the kitti_odometry_poses folder")
    args = parser.parse_args()
    trajectory = read_kitti(args.data / "poses" / "00.txt", times_path=args.data / "times" / "00.txt")
    assert trajectory.timestamps is not None
    args.out.mkdir(parents=True, exist_ok=True)
    for name, frames in PASSES.items():
        write_pass(args.out, name, frames, trajectory.poses, trajectory.timestamps, args.seed)


if __name__ == "__main__":
    main()
