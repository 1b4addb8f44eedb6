"""The merge's joint graph: the solve from given start poses, false loops between two sessions
under each joint solver, and what merge.json records of the joint solve and each pair's loops
(docs/merge.md, "The joint graph")."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.config import Config
from deformap.errors import ConfigError
from deformap.maps import Map
from deformap.multisession.joint import Link, solve_joint

CONFIG = Config().replace(retrieval="exact")


def _line_map(name: str, n: int, heading: float = 0.0) -> Map:
    """A straight drive of n poses 1 m apart along ``heading`` with exact odometry."""
    truth = np.column_stack([np.arange(n) * np.cos(heading), np.arange(n) * np.sin(heading), np.full(n, heading)])
    odo = se2.relative_motions(truth)
    cov = np.tile(np.diag([1e-4, 1e-4, 1e-4]), (n - 1, 1, 1))
    return Map.from_odometry(name=name, odometry=odo, odometry_cov=cov, descriptors=np.ones((n, 4), dtype=np.float32),
                             ground_truth=truth)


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


@pytest.mark.parametrize("solver", ["gnc", "cycle-gate"])
def test_false_loops_between_two_sessions_are_dropped(solver):
    # Two parallel drives placed 3 m apart, exact odometry; 40 true loops tie pose i of a to pose
    # i of b. False: one loop a:100 -> b:160 (60 m off, (60 / 5)^2 = 144 > 11.34) in a link of its
    # own, and a link of 16 loops a:i -> b:i+60, which agree with each other exactly (one rigid
    # shift of 60 m) but not with the true loops.
    a, b = _line_map("a", 200), _line_map("b", 200)
    placed = np.array([0.0, 3.0, 0.0])
    true = Link("a", "b", np.column_stack([np.arange(0, 200, 5), np.arange(0, 200, 5)]), placed)
    single = Link("a", "b", np.array([[100, 160]]), placed)
    group = Link("a", "b", np.column_stack([np.arange(60, 140, 5), np.arange(60, 140, 5) + 60]), placed)
    config = CONFIG.replace(merge={"joint_solver": solver})
    joint = solve_joint([a, b], [true, single, group], config)
    n = len(true.loops)
    assert joint.details["solver"] == solver
    assert joint.inlier[:n].all() and not joint.inlier[n:].any()
    np.testing.assert_allclose(joint.poses["b"][:, :2], joint.poses["a"][:, :2], atol=1e-6)
    if solver == "cycle-gate":
        # The lone loop has no partner in its link (left out of the start, never re-admitted);
        # the group passes its pair cycles and goes in the gate's second round.
        assert joint.details["unsupported"] == 1 and joint.details["gate_rounds"] == 2


def test_a_solve_without_selection_keeps_every_loop_and_the_cauchy_kernel_bounds_a_false_ones_pull():
    # The never-worse check's core map: the same two drives with 40 true loops and one false loop
    # 60 m off. Without selection every loop counts as kept; under the Cauchy kernel the lone
    # false loop moves the drives by centimetres, not towards its 60 m (plain least squares would
    # pull them about 1.5 m along: 1 loop against 40).
    a, b = _line_map("a", 200), _line_map("b", 200)
    placed = np.array([0.0, 3.0, 0.0])
    true = Link("a", "b", np.column_stack([np.arange(0, 200, 5), np.arange(0, 200, 5)]), placed)
    false = Link("a", "b", np.array([[100, 160]]), placed)
    core = solve_joint([a, b], [true, false], CONFIG, select_loops=False)
    assert core.details["solver"] == "cauchy" and core.inlier.all() and core.iterations > 0
    along = core.poses["b"][:, 0] - core.poses["a"][:, 0]
    assert np.abs(along).max() < 0.2
    np.testing.assert_allclose(core.poses["b"][:, 1], core.poses["a"][:, 1], atol=0.05)


def test_joint_solver_must_be_known():
    with pytest.raises(ConfigError, match="merge.joint_solver.*'cycle-gate'.*'ransac'"):
        CONFIG.replace(merge={"joint_solver": "ransac"})


@pytest.mark.slow
def test_merge_records_the_joint_solve_and_each_pairs_loops(tmp_path):
    from deformap.multisession.run import merge
    from deformap.testing.sessions import merge_test_config, write_small_world

    files = write_small_world(tmp_path / "world", sessions=3, seed=0)[1:]   # t1 and t2 share a street
    payload = merge(files, tmp_path / "m", config=merge_test_config(), workers=1, plots=False).payload
    rounds = [r for r in payload["joint"]["rounds"] if not r.get("core")]   # the core solve, when any, comes first
    assert len(rounds) == 1 and rounds[0]["loops"] == payload["joint"]["loops"] > 0
    tested = payload["joint"]["never_worse"]["stretches"]
    assert payload["joint"]["never_worse"]["stretches_dropped"] == sum(not c["kept"] for c in tested)
    by_pair = {(p["query"], p["reference"]): p for p in payload["pairs"]}
    for q, r in payload["accepted_pairs"]:
        assert by_pair[(q, r)]["joint_loops"] > 0          # an accepted pair keeps its loops
    assert sum(p["joint_loops"] for p in payload["pairs"]) == payload["joint"]["loops"]
