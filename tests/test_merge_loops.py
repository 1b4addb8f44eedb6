"""The merge's loop selection: the heading gate of a consistent loop, joint-level gathering on a
hand-made pair, and the joint solve from given start poses (docs/merge.md, "The loops")."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deformap import se2
from deformap.config import Config
from deformap.maps import Map
from deformap.multisession.joint import Link, solve_joint
from deformap.multisession.regather import gather_pair
from deformap.multisession.verify import loop_consistent

CONFIG = Config(retrieval="exact")


def _line_map(name: str, n: int, heading: float = 0.0) -> Map:
    """A straight drive of n poses 1 m apart along ``heading`` with exact odometry."""
    truth = np.column_stack([np.arange(n) * np.cos(heading), np.arange(n) * np.sin(heading), np.full(n, heading)])
    odo = se2.relative_motions(truth)
    cov = np.tile(np.diag([1e-4, 1e-4, 1e-4]), (n - 1, 1, 1))
    return Map.from_odometry(name=name, odometry=odo, odometry_cov=cov, descriptors=np.ones((n, 4), dtype=np.float32),
                             ground_truth=truth)


def test_heading_gate_by_hand():
    # Query pose 0 faces east; reference poses face east, 0.1 rad, 0.4 rad and north (pi/2),
    # all at the same position: under the loop sigma (5 m, 0.5 rad) each passes chi2(0.99, 3) =
    # 11.34 ((pi/2 / 0.5)^2 = 9.87), the 0.15 rad gate keeps only the first two.
    q = np.zeros((1, 3))
    r = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.4], [0.0, 0.0, np.pi / 2]])
    loops = np.array([[0, 0], [0, 1], [0, 2], [0, 3]])
    assert CONFIG.loop_sigma_xy_m == 5.0 and CONFIG.merge_max_heading_rad == 0.15
    np.testing.assert_array_equal(loop_consistent(q, r, loops, CONFIG), [True, True, False, False])
    # The chi-square part still decides on position: 20 m apart fails ((20 / 5)^2 = 16 > 11.34).
    far = np.array([[20.0, 0.0, 0.0]])
    np.testing.assert_array_equal(loop_consistent(q, far, np.array([[0, 0]]), CONFIG), [False])
    # A gate of pi lets every heading through.
    np.testing.assert_array_equal(loop_consistent(q, r, loops, CONFIG.replace(merge_max_heading_rad=np.pi)),
                                  [True, True, True, True])


def test_gather_pair_keeps_a_shared_street_and_drops_a_crossing():
    # Two drives along the same 300 m street (the reference 2 m to the side, same direction), and
    # C = each query pose to the reference pose at the same x plus one 40 m off: in the joint map
    # below (each at its true place) the 300 same-x pairs are within D and face the same way.
    a, b = _line_map("a", 300), _line_map("b", 300)
    b_poses = b.poses + [0.0, 2.0, 0.0]
    i = np.arange(300)
    c = np.concatenate([np.column_stack([i, i]), np.column_stack([i[:260], i[:260] + 40])])
    g = gather_pair(a, b, a.poses, b_poses, c, CONFIG)
    assert g.candidates == 300 and g.consistent == 300
    assert g.overlap_m == (300.0, 300.0) and g.accepted
    assert g.loops.shape[0] == min(300, CONFIG.merge_max_loops)
    # A north-bound street crossing at x = 150: its C pairs within D face pi/2 away (gate) and the
    # few within D cover no 100 m stretch (extent): nothing is given to the joint graph.
    n = _line_map("n", 300, heading=np.pi / 2)
    n_poses = n.poses + [150.0, -150.0, 0.0]
    g = gather_pair(a, n, a.poses, n_poses, np.column_stack([i, i]), CONFIG)
    assert g.consistent == 0 and not g.accepted and g.loops.shape == (0, 2)


def test_solve_joint_from_given_start_poses_reaches_the_same_optimum():
    # Exact odometry, loops at the same x between two parallel drives placed 3 m apart: the
    # identity loops pull them together; starting from the first solution again changes nothing.
    a, b = _line_map("a", 200), _line_map("b", 200)
    loops = np.column_stack([np.arange(0, 200, 5), np.arange(0, 200, 5)])
    link = Link("a", "b", loops, np.array([0.0, 3.0, 0.0]))
    first = solve_joint([a, b], [link], CONFIG)
    again = solve_joint([a, b], [link], CONFIG, initial=first.poses)
    for name in ("a", "b"):
        np.testing.assert_allclose(again.poses[name], first.poses[name], atol=1e-6)
    np.testing.assert_allclose(first.poses["b"][:, 1], first.poses["a"][:, 1], atol=1e-3)


@pytest.mark.slow
def test_merge_with_joint_rounds_records_rounds_and_pair_loops(tmp_path):
    from deformap.multisession.run import merge
    from deformap.testing.sessions import merge_test_config, write_small_world

    files = write_small_world(tmp_path / "world", sessions=3, seed=0)[1:]   # t1 and t2 share a street
    config = merge_test_config().replace(merge_joint_rounds=1)
    payload = merge(files, tmp_path / "m", config=config, workers=1, plots=False).payload
    rounds = payload["joint"]["rounds"]
    assert 1 <= len(rounds) <= 2 and rounds[0]["loops"] > 0
    assert payload["joint"]["loops"] == rounds[-1]["loops"]
    by_pair = {(p["query"], p["reference"]): p for p in payload["pairs"]}
    for q, r in payload["accepted_pairs"]:
        assert by_pair[(q, r)]["joint_loops"] > 0          # an accepted pair keeps its loops
    assert sum(p["joint_loops"] for p in payload["pairs"]) == payload["joint"]["loops"]
    pair_file = json.loads(next((tmp_path / "m" / "pairs").glob("*.json")).read_text())
    assert "correspondences" in pair_file                   # gathering reads the dense C
    # Without rounds the pair files do not carry C.
    plain = merge(files, tmp_path / "m0", workers=1, plots=False, config=merge_test_config()).payload
    assert len(plain["joint"]["rounds"]) == 1
    assert "correspondences" not in json.loads(next((tmp_path / "m0" / "pairs").glob("*.json")).read_text())
