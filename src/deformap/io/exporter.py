"""The merged trajectories of one hypothesis of a match, out to trajectory files (``deformap export``).

A match file holds, for its top hypotheses, the merged (deformed) poses of both maps in the
reference map's frame. Export writes them as ``query.<ext>`` and ``reference.<ext>`` with the
maps' own timestamps (TUM writes the pose index where a map has none; KITTI writes the times to
``<name>.times.txt`` beside the poses). For g2o, each file also carries its map's odometry edges
(information = inverse of the map's odometry covariance), and ``merged.g2o`` holds the whole merged
pose graph of the hypothesis as deformap solved it (docs/design.md): query vertices ``0..Q-1``,
reference vertices ``Q..Q+R-1``, both maps' odometry edges and one loop edge ``q -> Q+r`` per
constraint ``(q, r)`` with identity measurement and the loop information
``diag(1/σxy², 1/σxy², 1/σθ²)`` of the match's config, so any g2o reader (gtsam's ``readG2o``) can
re-optimise it. deformap also fixes the gauge with a tight prior on the first reference pose: the
file says so with ``FIX Q`` (g2o's own convention; gtsam's reader skips it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deformap.config import Config
from deformap.errors import InputError
from deformap.io import g2o
from deformap.io.match import MatchFile, StoredHypothesis
from deformap.io.poses import Plane
from deformap.io.trajectory import TRAJECTORY_FORMATS, format_names, get_format, odometry_edges
from deformap.maps import Map


def pick_hypothesis(match: MatchFile, rank: int, path: str, query: Map, reference: Map) -> StoredHypothesis:
    """Hypothesis ``rank`` (1-based) of ``match``, checked to have merged poses that fit the maps."""
    found = [h for h in match.hypotheses if h.rank == rank]
    if not found:
        ranks = [h.rank for h in match.hypotheses]
        raise InputError(f"{path}: field 'hypotheses': no rank {rank} (the file has ranks "
                         f"{', '.join(map(str, ranks[:10]))}{' ...' if len(ranks) > 10 else ''})" if ranks
                         else f"{path}: field 'hypotheses': the match has no hypothesis")
    h = found[0]
    if h.merged_query is None or h.merged_reference is None:
        raise InputError(f"{path}: rank {rank} field 'merged_poses': not in the file (merged poses are kept for the "
                         f"top {match.payload.get('keep_poses', '?')} hypotheses; rerun match with --keep-poses {rank}"
                         + (f"; the hypothesis failed: {h.failed}" if h.failed else "") + ")")
    if h.merged_query.shape[0] != len(query):
        raise InputError(f"{path}: rank {rank} field 'merged_poses.query': {h.merged_query.shape[0]} poses but the "
                         f"query map has {len(query)}")
    if h.merged_reference.shape[0] != len(reference):
        raise InputError(f"{path}: rank {rank} field 'merged_poses.reference': {h.merged_reference.shape[0]} poses "
                         f"but the reference map has {len(reference)}")
    return h


def loop_edges(constraints: np.ndarray, query_size: int, config: Config) -> g2o.G2oEdges:
    """One identity edge ``q -> Q+r`` per constraint with the information of the config's loop model."""
    c = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
    info = config.loops.information()
    return g2o.G2oEdges.from_arrays(c[:, 0], c[:, 1] + query_size, np.zeros((c.shape[0], 3)),
                                    np.tile(info, (c.shape[0], 1, 1)))


def write_trajectory(path: Path, fmt: str, poses: np.ndarray, m: Map, plane: Plane | None) -> list[Path]:
    """Write one map's (merged) poses in ``fmt`` (its writer in the format table); the files written."""
    return get_format(fmt, path).write(path, poses, m, plane)


def export_hypothesis(out_dir: Path, fmt: str, h: StoredHypothesis, query: Map, reference: Map, config: Config,
                      plane: Plane | None = None) -> list[Path]:
    """Write the merged query and reference trajectories of ``h`` (and for g2o the merged graph)."""
    if fmt not in TRAJECTORY_FORMATS:
        raise InputError(f"--format {fmt}: choose one of {', '.join(format_names())}")
    assert h.merged_query is not None and h.merged_reference is not None
    ext = TRAJECTORY_FORMATS[fmt].extension
    written = write_trajectory(out_dir / f"query.{ext}", fmt, h.merged_query, query, plane)
    written += write_trajectory(out_dir / f"reference.{ext}", fmt, h.merged_reference, reference, plane)
    if fmt == "g2o":
        q = len(query)
        edges = g2o.G2oEdges.concatenate([odometry_edges(query), odometry_edges(reference, q),
                                          loop_edges(h.constraints, q, config)])
        written.append(g2o.write_g2o(out_dir / "merged.g2o", np.vstack([h.merged_query, h.merged_reference]), edges,
                                     fixed=(q,)))
    return written
