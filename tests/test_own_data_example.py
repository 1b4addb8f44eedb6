"""The README's worked example end to end: KITTI 00 passes imported, matched, exported, and evo's
APE of the exported files agreeing with ``deformap evaluate``'s trajectory error."""

from __future__ import annotations

import json
import runpy
import sys
from pathlib import Path

import numpy as np
import pytest

from deformap.cli.app import main

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "data" / "kitti_odometry_poses"


def _run(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0, argv


def _evo_rmse(gt: Path, est: Path) -> float:
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt))
    traj = file_interface.read_tum_trajectory_file(str(est))
    ref, traj = sync.associate_trajectories(ref, traj)
    traj.align(ref)  # SE(3) Umeyama, as evo_ape --align
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


def _concatenate(first: Path, second: Path, out: Path) -> Path:
    lines = first.read_text().splitlines() + [ln for ln in second.read_text().splitlines() if not ln.startswith("#")]
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.slow
def test_worked_example_with_evo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("evo")
    if not (KITTI / "poses" / "00.txt").is_file():
        pytest.skip("shared KITTI poses absent")
    monkeypatch.setattr(sys, "argv", ["kitti_two_passes.py", "--out", str(tmp_path), "--data", str(KITTI)])
    runpy.run_path(str(ROOT / "examples" / "kitti_two_passes.py"), run_name="__main__")
    for p in ("query", "reference"):
        _run(["import", str(tmp_path / f"{p}_est.txt"), "--times", str(tmp_path / f"{p}_est.times.txt"),
              "--descriptors", str(tmp_path / f"{p}_desc.npz"), "--ground-truth", str(tmp_path / f"{p}_gt.tum"),
              "--downsample", "--name", p, "-o", str(tmp_path / f"{p}.npz")])
    maps = [str(tmp_path / "query.npz"), str(tmp_path / "reference.npz")]
    _run(["match", *maps, "-o", str(tmp_path / "match.json")])
    _run(["evaluate", str(tmp_path / "match.json"), *maps, "--json", str(tmp_path / "eval.json")])
    _run(["export", str(tmp_path / "match.json"), *maps, "--rank", "1", "-o", str(tmp_path / "exported")])
    ate = json.loads((tmp_path / "eval.json").read_text())["ate"]["rank_1"]
    both = _evo_rmse(_concatenate(tmp_path / "reference_gt.tum", tmp_path / "query_gt.tum", tmp_path / "gt.tum"),
                     _concatenate(tmp_path / "exported" / "reference.tum", tmp_path / "exported" / "query.tum",
                                  tmp_path / "est.tum"))
    assert both == pytest.approx(ate["merged_m"], rel=1e-6)
    for p in ("query", "reference"):
        assert np.isfinite(_evo_rmse(tmp_path / f"{p}_gt.tum", tmp_path / "exported" / f"{p}.tum"))
