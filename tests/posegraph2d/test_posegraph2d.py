"""deformap solve's 2-D pose graphs: the cycle tests, the methods on hand-checkable graphs, the
false-loop generator, the reader's checks and the command's output."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.cli.app import main
from deformap.errors import ConfigError, TrajectoryFileError
from deformap.posegraph2d.cycles import CycleTests, bound
from deformap.posegraph2d.factors import loop_chi2
from deformap.posegraph2d.files import read_pose_graph, read_solve_params
from deformap.posegraph2d.graph import Edges, PoseGraph2D
from deformap.posegraph2d.methods import method_names, variance_factor
from deformap.posegraph2d.outliers import GROUP_SIZE, add_false_loops
from deformap.posegraph2d.params import SolveParams
from deformap.posegraph2d.solve import solve_graph

ODO_INFO = np.diag([1e4, 1e4, 1e4])  # 1 cm, 0.01 rad per step
LOOP_INFO = np.diag([1e4, 1e4, 1e4])


def _graph(truth: np.ndarray, loops: list[tuple[int, int, np.ndarray]], odo_info: np.ndarray = ODO_INFO,
           noise: float = 0.0, seed: int = 0) -> PoseGraph2D:
    """A graph of the true poses' odometry (optionally noisy) and the given loops (measurements as given)."""
    rng = np.random.default_rng(seed)
    steps = se2.between(truth[:-1], truth[1:]) + rng.normal(0.0, noise, (len(truth) - 1, 3))
    n = len(truth)
    odo = Edges(np.arange(n - 1), np.arange(1, n), steps, np.repeat(odo_info[None], n - 1, axis=0),
                np.zeros(n - 1, dtype=np.int64))
    lp = Edges(np.array([a for a, _, _ in loops], dtype=np.int64), np.array([b for _, b, _ in loops], dtype=np.int64),
               np.array([z for _, _, z in loops], dtype=np.float64).reshape(-1, 3),
               np.repeat(LOOP_INFO[None], len(loops), axis=0), np.zeros(len(loops), dtype=np.int64))
    return PoseGraph2D(np.arange(n), se2.integrate(steps, start=truth[0]), odo, lp)


def _square(side: int = 3) -> np.ndarray:
    """One lap of a side x side metre square, 1 m steps, turning left at the corners, plus the
    closing pose (back at the start)."""
    poses, heading, xy = [], 0.0, np.zeros(2)
    for _ in range(4):
        for _ in range(side):
            poses.append([xy[0], xy[1], heading])
            xy = xy + np.array([np.cos(heading), np.sin(heading)])
        heading += np.pi / 2
    poses.append([xy[0], xy[1], se2.wrap_angle(heading)])
    return np.array(poses)


def _true_loop(truth: np.ndarray, a: int, b: int) -> tuple[int, int, np.ndarray]:
    return a, b, se2.between(truth[a], truth[b])


def test_square_with_a_false_diagonal_rejects_the_diagonal() -> None:
    truth = _square()  # 13 poses; pose 12 is pose 0 again; pose 6 the far corner
    false = (0, 6, np.array([0.0, 0.0, 0.0]))  # "pose 6 is where pose 0 is": 4.24 m wrong
    g = _graph(truth, [_true_loop(truth, 0, 12), false])
    tests = CycleTests(g.chain(), g.loops)
    chi = tests.odometry_chi2()
    assert chi[0] < 1e-9  # the true loop closes the odometry exactly
    assert chi[1] > 1e4  # 4.24 m against 1 cm odometry over 6 steps
    for method in ("cycle-gate", "pcm", "gnc"):
        solved = solve_graph(g, method)
        assert solved.selection.inlier.tolist() == [True, False], method
        np.testing.assert_allclose(se2.between(solved.selection.poses[0], solved.selection.poses[12]), 0, atol=1e-6)
    # without selection the diagonal bends the square
    bent = solve_graph(g, "none").selection.poses
    assert np.linalg.norm(bent[6, :2] - bent[0, :2]) < 3.0


def test_pair_cycle_of_two_loops_agreeing_on_the_drift_is_consistent() -> None:
    truth = se2.integrate(np.tile([1.0, 0.0, 2 * np.pi / 40], (79, 1)))  # two laps of a 40-pose ring
    g = _graph(truth, [_true_loop(truth, 3, 43), _true_loop(truth, 5, 45),
                       (6, 46, np.array([2.0, 0.0, 0.0]))])  # two true, one 2 m off
    t = CycleTests(g.chain(), g.loops)
    ch = t.pair_chi2(np.array([0, 0]), np.array([1, 2]))
    assert ch[0] < 1e-9 and ch[1] > 1e3
    a, b = t.window_pairs(2)
    assert sorted(zip(a.tolist(), b.tolist())) == [(0, 1), (1, 2)]  # (3, 6) are 3 poses apart


def test_reversed_edge_is_the_same_measurement() -> None:
    rng = np.random.default_rng(3)
    poses = rng.normal(0, 2, (5, 3))
    z = se2.between(poses[1], poses[4]) + rng.normal(0, 0.05, 3)
    info = np.array([[30.0, 2.0, 1.0], [2.0, 20.0, -1.0], [1.0, -1.0, 50.0]])
    e = Edges(np.array([1]), np.array([4]), z[None], info[None], np.zeros(1, dtype=np.int64))
    flipped = Edges(np.array([4]), np.array([1]), se2.inverse(z)[None], info[None], np.zeros(1, dtype=np.int64))
    flipped_fwd = flipped.forward()
    assert (flipped_fwd.i[0], flipped_fwd.j[0]) == (1, 4)
    # to first order the same residual: equal up to the noise's second order
    np.testing.assert_allclose(loop_chi2(e.forward(), poses), loop_chi2(e, poses))
    np.testing.assert_allclose(loop_chi2(flipped_fwd, poses), loop_chi2(flipped, poses), rtol=0.05)


def _ring_with_group(odo_info: np.ndarray, seed: int = 0) -> tuple[PoseGraph2D, np.ndarray]:
    """Three laps of a 40-pose ring (radius about 6.4 m) with noisy odometry: 80 true loops between
    laps, then one group of 10 false loops that glue poses 2..11 to the far side of the ring
    (poses 62..71 claimed to be 2..11's places), mutually consistent by construction."""
    truth = se2.integrate(np.tile([1.0, 0.0, 2 * np.pi / 40], (119, 1)))
    rng = np.random.default_rng(seed)
    loops = [(k, k + 40, se2.between(truth[k], truth[k + 40]) + rng.normal(0, 0.005, 3)) for k in range(80)]
    g = _graph(truth, loops, odo_info=odo_info, noise=0.002, seed=seed)
    steps, _ = g.chain_steps()
    dead = se2.integrate(steps)
    z0 = np.zeros(3)
    group = [(2 + k, 62 + k, se2.compose(se2.compose(se2.inverse(se2.between(dead[2], dead[2 + k])), z0),
                                       se2.between(dead[62], dead[62 + k]))) for k in range(GROUP_SIZE)]
    spoiled = g.with_loops(Edges.concatenate([g.loops, _graph(truth, group).loops]))
    return spoiled, np.r_[np.zeros(80, bool), np.ones(GROUP_SIZE, bool)]


def test_ring_with_a_consistent_group_precise_odometry_rejects_it_by_the_odometry_cycle() -> None:
    g, is_false = _ring_with_group(ODO_INFO)
    t = CycleTests(g.chain(), g.loops)
    group = np.flatnonzero(is_false)
    a, b = np.meshgrid(group, group)
    assert t.pair_chi2(a.ravel(), b.ravel()).max() < 1e-6  # the group agrees with itself exactly
    assert (t.odometry_chi2()[is_false] > bound(0.99)).all()  # but not with 60 poses of 1 cm odometry
    solved = solve_graph(g, "cycle-gate")
    assert solved.selection.inlier.tolist() == (~is_false).tolist()


def test_ring_with_a_consistent_group_loose_odometry_goes_to_the_global_gate() -> None:
    """Odometry information 1e4 times too loose (1 m, 1 rad per step): the cycle tests cannot tell
    the group from the truth (it passes the odometry cycle and supports itself), so the residual
    gate decides: 80 true loops hold the ring's shape and, with the kernel at the variance factor
    the short cycles measure, the group's residuals fail."""
    g, is_false = _ring_with_group(np.eye(3))
    t = CycleTests(g.chain(), g.loops)
    assert (t.odometry_chi2()[is_false] <= bound(0.99)).all()
    solved = solve_graph(g, "cycle-gate")
    assert solved.selection.inlier.tolist() == (~is_false).tolist()
    assert solved.selection.details["variance_factor"] < 1e-2  # the short cycles say the file is loose
    # What the others make of it: every pair cycle passes (the group agrees with itself, and its
    # cycles with the true loops run through 40+ poses of loose odometry), so PCM's maximum clique
    # is every loop, group included; GNC-TLS keeps the group too (the convex start bends the ring
    # onto it). DCS, like the gate, drops it.
    assert solve_graph(g, "pcm").selection.inlier.all()
    assert solve_graph(g, "gnc").selection.inlier.all()
    assert solve_graph(g, "dcs").selection.inlier.tolist() == (~is_false).tolist()


def test_every_method_on_a_small_graph_gives_one_decision_per_loop() -> None:
    truth = _square()
    g = _graph(truth, [_true_loop(truth, 0, 12), _true_loop(truth, 1, 12), (0, 6, np.zeros(3))])
    assert method_names() == ("none", "gnc", "gnc-default", "dcs", "pcm", "cycle-gate")
    for method in method_names():
        s = solve_graph(g, method).selection
        assert s.poses.shape == (13, 3) and s.inlier.shape == (3,) and s.weight.shape == (3,)
        assert np.isfinite(s.poses).all()
        np.testing.assert_allclose(s.poses[0], truth[0], atol=1e-3)  # the gauge: pose 0 stays


def test_solve_is_deterministic() -> None:
    g, _ = _ring_with_group(np.eye(3), seed=4)
    one, two = solve_graph(g, "cycle-gate").payload(), solve_graph(g, "cycle-gate").payload()
    for p in (one, two):
        p.pop("seconds"), p.pop("cpu_seconds")
    assert one == two


def test_generator_is_deterministic_for_a_seed_and_labels_what_it_adds() -> None:
    truth = se2.integrate(np.tile([1.0, 0.0, 2 * np.pi / 40], (119, 1)))
    g = _graph(truth, [_true_loop(truth, k, k + 40) for k in range(80)])
    for kind in ("random", "local", "grouped"):
        a, b = add_false_loops(g, kind, 30, seed=5), add_false_loops(g, kind, 30, seed=5)
        c = add_false_loops(g, kind, 30, seed=6)
        assert a.is_false.sum() == 30 and not a.is_false[:80].any()
        np.testing.assert_array_equal(a.graph.loops.measurement, b.graph.loops.measurement)
        np.testing.assert_array_equal(a.graph.loops.i, b.graph.loops.i)
        assert not np.array_equal(a.graph.loops.i, c.graph.loops.i)
        lo, hi = np.minimum(a.graph.loops.i, a.graph.loops.j), np.maximum(a.graph.loops.i, a.graph.loops.j)
        assert (hi - lo >= 2).all()  # never odometry
        if kind == "local":
            assert (hi[80:] - lo[80:] <= 20).all()
    grouped = add_false_loops(g, "grouped", 20, seed=1)
    t = CycleTests(grouped.graph.chain(), grouped.graph.loops)
    first = np.flatnonzero(grouped.is_false)[:GROUP_SIZE]
    assert t.pair_chi2(first[:-1], first[1:]).max() < 1e-9  # a group agrees with itself


def test_variance_factor_recovers_a_scale_and_never_loosens() -> None:
    rng = np.random.default_rng(0)
    sample = 0.04 * rng.chisquare(3, 20_000)
    assert variance_factor(sample) == pytest.approx(0.04, rel=0.05)
    assert variance_factor(9.0 * rng.chisquare(3, 1000)) == 1.0
    assert variance_factor(np.zeros(0)) == 1.0


G2O = """VERTEX_SE2 10 0 0 0
VERTEX_SE2 11 1 0 0
VERTEX_SE2 12 2 0 0

VERTEX_SE2 13 3 0 0
EDGE_SE2 10 11 1 0 0 100 0 0 100 0 100
EDGE_SE2 12 11 -1 0 0 100 0 0 100 0 100
EDGE_SE2 12 13 1 0 0 100 0 0 100 0 100
EDGE_SE2 10 13 3 0 0 100 0 0 100 0 100
FIX 10
"""


def test_reader_takes_ids_blank_lines_fix_and_reversed_odometry(tmp_path: Path) -> None:
    path = tmp_path / "g.g2o"
    path.write_text(G2O)
    g = read_pose_graph(path)
    assert g.ids.tolist() == [10, 11, 12, 13] and len(g.odometry) == 3 and len(g.loops) == 1
    assert g.fixed == (0,)
    steps, _ = g.chain_steps()
    np.testing.assert_allclose(steps, [[1, 0, 0]] * 3, atol=1e-12)
    edges_only = tmp_path / "e.g2o"
    edges_only.write_text("\n".join(line for line in G2O.splitlines() if not line.startswith("VERTEX")) + "\n")
    np.testing.assert_allclose(read_pose_graph(edges_only).initial[:, 0], [0, 1, 2, 3], atol=1e-12)


@pytest.mark.parametrize(("text", "where"), [
    (G2O.replace("EDGE_SE2 12 13 1 0 0 100 0 0 100 0 100\n", ""), "no odometry edge between vertices 12 and 13"),
    (G2O.replace("EDGE_SE2 10 13 3 0 0 100 0 0 100 0 100", "EDGE_SE2 10 13 3 0 0 100 0 0 -100 0 100"),
     ":9: field 'I11..I33'"),
    (G2O.replace("EDGE_SE2 10 13 3", "EDGE_SE2 10 17 3"), ":9: field 'j': vertex 17 has no VERTEX_SE2"),
    ("EDGE_SE2 0 1 1 0 0 100 0 0 100 0 100\nEDGE_SE2 3 4 1 0 0 100 0 0 100 0 100\n",
     "not consecutive: 1 is followed by 3"),
    (G2O.replace("EDGE_SE2 10 13 3 0 0", "EDGE_SE2 10 13 3 0 zero"), ":9: field 'dtheta'"),
])
def test_bad_graph_exits_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, where: str) -> None:
    path = tmp_path / "bad.g2o"
    path.write_text(text)
    with pytest.raises(SystemExit) as info:
        main(["solve", str(path), "-o", str(tmp_path / "out.json")])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and where in err
    assert not (tmp_path / "out.json").exists()
    with pytest.raises(TrajectoryFileError):
        read_pose_graph(path)


def test_solve_command_writes_the_spec_keys_and_the_outputs(tmp_path: Path) -> None:
    path = tmp_path / "g.g2o"
    path.write_text(G2O)
    out, g2o, tum = tmp_path / "o.json", tmp_path / "o.g2o", tmp_path / "o.tum"
    with pytest.raises(SystemExit) as info:
        main(["solve", str(path), "-o", str(out), "--g2o", str(g2o), "--tum", str(tum)])
    assert info.value.code == 0
    payload = json.loads(out.read_text())
    assert {"poses", "vertex_ids", "loops", "method", "seconds", "config", "seed"} <= set(payload)
    assert payload["vertex_ids"] == [10, 11, 12, 13] and payload["method"] == "cycle-gate"
    assert payload["loops"] == [{"from": 10, "to": 13, "inlier": True, "weight": 1.0}]
    np.testing.assert_allclose(payload["poses"], [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], atol=1e-6)
    assert read_pose_graph(g2o).ids.tolist() == [10, 11, 12, 13]
    assert len(tum.read_text().splitlines()) == 5  # header and 4 poses
    config = tmp_path / "c.json"
    config.write_text(json.dumps({"solve": {"window": 7}}))
    assert read_solve_params(config).window == 7
    assert read_solve_params(out) == SolveParams()  # a result file's record reads back
    config.write_text(json.dumps({"solve": {"windows": 7}}))
    with pytest.raises(ConfigError, match="windows"):
        read_solve_params(config)


def test_cycle_norms_follow_chi_square_3_under_the_noise_model() -> None:
    """Monte Carlo of the first-order covariances: odometry and loop noise drawn as the model says
    (right perturbations with the edges' covariances); the squared norms of true cycles then
    average 3, the mean of χ²(3), for an odometry cycle, two loops apart and two loops whose
    odometry intervals overlap (steps walked twice)."""
    rng = np.random.default_rng(11)
    truth = se2.integrate(np.tile([1.0, 0.0, 2 * np.pi / 40], (59, 1)))
    from deformap.geometry import lie2

    odo_cov, loop_cov = np.diag([0.01**2, 0.02**2, 0.004**2]), np.diag([0.03**2, 0.01**2, 0.01**2])
    pairs = [(0, 10), (20, 30), (5, 45), (7, 47)]  # (0,10)+(20,30) overlap on steps 10..19
    chis = []
    for _ in range(400):
        steps = se2.compose(se2.between(truth[:-1], truth[1:]),
                            lie2.exp(rng.multivariate_normal(np.zeros(3), odo_cov, len(truth) - 1)))
        z = se2.compose(np.array([se2.between(truth[a], truth[b]) for a, b in pairs]),
                        lie2.exp(rng.multivariate_normal(np.zeros(3), loop_cov, len(pairs))))
        n = len(truth)
        g = PoseGraph2D(np.arange(n), truth, Edges(np.arange(n - 1), np.arange(1, n), steps,
                                                   np.repeat(np.linalg.inv(odo_cov)[None], n - 1, axis=0),
                                                   np.zeros(n - 1, dtype=np.int64)),
                        Edges(np.array([a for a, _ in pairs]), np.array([b for _, b in pairs]), z,
                              np.repeat(np.linalg.inv(loop_cov)[None], len(pairs), axis=0),
                              np.zeros(len(pairs), dtype=np.int64)))
        t = CycleTests(g.chain(), g.loops)
        chis.append(np.r_[t.odometry_chi2()[2], t.pair_chi2(np.array([0, 2]), np.array([1, 3]))])
    mean = np.mean(chis, axis=0)
    assert ((mean > 2.5) & (mean < 3.5)).all(), mean
