"""The match file, ``deformap match`` and ``deformap evaluate``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deformap import methods
from deformap.atomic import write_json
from deformap.cli.app import main
from deformap.config import Config
from deformap.evaluation import evaluate_hypothesis
from deformap.io.map import write_map
from deformap.io.match import match_payload, read_match
from deformap.testing.correspondences import brute_force, from_pairs
from deformap.testing.roads import road_pair

SMALL = Config().replace(seeds=3, keep=2, iterations=2)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("match")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    write_map(d / "q.npz", rp.query)
    write_map(d / "r.npz", rp.reference)
    c = brute_force(rp.query, rp.reference)
    res = methods.multiple(rp.query, rp.reference, c, SMALL)
    write_json(d / "m.json", match_payload(res, SMALL, keep_poses=4))
    (d / "config.json").write_text(json.dumps(SMALL.to_dict()))
    return d, rp, res


def _run(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as info:
        main(argv)
    return int(info.value.code)


def test_match_file_round_trip(files) -> None:
    d, rp, res = files
    stored = read_match(d / "m.json")
    payload = json.loads((d / "m.json").read_text())
    assert stored.method == "multiple" and len(stored.hypotheses) == len(res) == 7
    assert payload["seed"] is None and payload["config"]["paper"]["keep"] == 2
    assert [h["rank"] for h in payload["hypotheses"]] == list(range(1, 8))
    assert sum("merged_poses" in h for h in payload["hypotheses"]) == 4
    for h, s in zip(res, stored.hypotheses):
        np.testing.assert_array_equal(h.correspondences, s.correspondences)
        np.testing.assert_array_equal(h.constraints, s.constraints)
        assert h.score == s.score
    np.testing.assert_allclose(stored.hypotheses[0].merged_query, res[0].merged_query)
    assert len(payload["hypotheses"][0]["correspondences"]) == len(rp.query)


def test_evaluate_command(files, capsys) -> None:
    d, rp, res = files
    assert _run(["evaluate", str(d / "m.json"), str(d / "q.npz"), str(d / "r.npz"), "--json", str(d / "e.json")]) == 0
    out = json.loads((d / "e.json").read_text())
    # merged poses stored for the top 4 of 7 only: X = 5 and 10 cannot be judged and are not reported
    assert set(out["precision"]) == {"1", "2"} and out["x_not_judged"] == [5, 10]
    assert "config" in out and "seed" in out
    assert out["hypotheses_judged"] == 4
    q1 = evaluate_hypothesis(rp.query.ground_truth, rp.reference.ground_truth, res[0].merged_query,
                             res[0].merged_reference, res[0].correspondences, 10.0)
    assert out["precision"]["1"] == pytest.approx(q1.precision)
    assert out["f_measure"]["1"] == pytest.approx(q1.f_measure)
    assert "precision" in capsys.readouterr().err
    # SPEC section 11: the verdict's truth and each map's ATE aligned alone, before and after
    from deformap.session_evaluation import street_sharing
    from deformap.trajectory_error import single_map_error

    street = street_sharing(rp.query.ground_truth, rp.reference.ground_truth, 10.0)
    assert out["verdict"] == "match"  # a match file without a verdict, with hypotheses (the fallback)
    assert out["verdict_truth"]["street"] == street.kind
    assert out["verdict_right"] == (q1.precision >= 0.5 and street.kind != "shares no street")
    ate = out["ate_aligned_alone"]
    assert ate["query"]["dead_reckoning"] == pytest.approx(single_map_error(rp.query.poses, rp.query.ground_truth))
    assert ate["reference"]["after"] == pytest.approx(single_map_error(res[0].merged_reference,
                                                                       rp.reference.ground_truth))


def test_evaluate_rejects_bad_inputs(files, tmp_path, capsys) -> None:
    d, rp, _ = files
    args = [str(d / "q.npz"), str(d / "r.npz"), "--json", str(tmp_path / "e.json")]
    assert _run(["evaluate", str(d / "config.json"), *args]) == 2
    assert "not a match output" in capsys.readouterr().err
    (tmp_path / "x.json").write_text("[1, 2")
    assert _run(["evaluate", str(tmp_path / "x.json"), *args]) == 2
    no_gt = tmp_path / "nogt.npz"
    write_map(no_gt, rp.query.replace(ground_truth=None))
    assert _run(["evaluate", str(d / "m.json"), str(no_gt), str(d / "r.npz"), "--json", str(tmp_path / "e.json")]) == 2
    assert "no ground truth" in capsys.readouterr().err
    # Maps that do not fit the match file (the reference as the query).
    assert _run(["evaluate", str(d / "m.json"), str(d / "r.npz"), str(d / "r.npz"), "--json", str(tmp_path / "e.json")]) == 2
    assert not (tmp_path / "e.json").exists()


def test_empty_result_is_well_formed(files, tmp_path) -> None:
    d, rp, _ = files
    empty = methods.single(rp.query, rp.reference, from_pairs(np.zeros((0, 2), int), np.zeros(0)))
    write_json(tmp_path / "m.json", match_payload(empty, Config()))
    assert read_match(tmp_path / "m.json").hypotheses == ()
    assert _run(["evaluate", str(tmp_path / "m.json"), str(d / "q.npz"), str(d / "r.npz"),
                 "--json", str(tmp_path / "e.json")]) == 0
    out = json.loads((tmp_path / "e.json").read_text())
    assert out["f_measure"]["1"] == 0.0 and out["hypotheses_judged"] == 0


def test_match_command(files, tmp_path) -> None:
    pytest.importorskip("deformap.retrieval")
    d, rp, _ = files
    out, png, cfg = tmp_path / "m.json", tmp_path / "m.png", tmp_path / "c.json"
    # The maps are small (121 reference images, 32-d descriptors): a small PCA and code.
    cfg.write_text(json.dumps(SMALL.replace(pca_dim=16, code_bits=8).to_dict()))
    code = _run(["match", str(d / "q.npz"), str(d / "r.npz"), "--method", "single", "-o", str(out),
                 "--plot", str(png), "--keep-poses", "2", "--config", str(cfg)])
    assert code == 0
    payload = json.loads(out.read_text())
    assert payload["method"] == "single" and len(payload["hypotheses"]) <= SMALL.retrieval.seeds
    assert all(len(h["correspondences"]) == len(rp.query) for h in payload["hypotheses"])
    assert png.stat().st_size > 1000
    assert _run(["match", str(d / "q.npz"), str(d / "r.npz"), "--method", "best", "-o", str(out)]) == 2


def test_plot_without_ground_truth(files, tmp_path) -> None:
    from deformap.plotting.matching import plot_match

    _, rp, res = files
    path: Path = tmp_path / "p.png"
    plot_match(path, rp.query.replace(ground_truth=None), rp.reference, res[0].merged_query,
               res[0].merged_reference, res[0].constraints, "best")
    assert path.read_bytes()[:4] == b"\x89PNG"


def test_evaluate_counts_failed_hypotheses_as_zero(files, tmp_path) -> None:
    d, rp, _ = files
    res = methods.single(rp.query, rp.reference, brute_force(rp.query, rp.reference), SMALL.replace(solver_max_iterations=1))
    assert res.failed == len(res) == SMALL.retrieval.seeds
    write_json(tmp_path / "m.json", match_payload(res, SMALL))
    payload = json.loads((tmp_path / "m.json").read_text())
    assert all(h["score"] is None and h["failed"] and "merged_poses" not in h for h in payload["hypotheses"])
    assert _run(["evaluate", str(tmp_path / "m.json"), str(d / "q.npz"), str(d / "r.npz"),
                 "--json", str(tmp_path / "e.json")]) == 0
    out = json.loads((tmp_path / "e.json").read_text())
    assert out["hypotheses_judged"] == SMALL.retrieval.seeds
    assert out["precision"]["1"] == 0.0 and out["recall"]["10"] == 0.0
    assert all(h["tp"] == 0 and h["fp"] == 0 and h["fn"] > 0 for h in out["per_hypothesis"])
