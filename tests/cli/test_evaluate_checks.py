"""Issue 16, finding 5: ``evaluate`` judges only what it can. The match file records the maps it
was made from (name, pose count, content hash) and evaluate refuses others; depths X beyond the
hypotheses that kept merged poses are not reported (and the terminal says so)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.cli.app import main
from deformap.config import Config
from deformap.fingerprint import map_content_hash, map_fingerprint
from deformap.io.map import read_map as load_map, write_map as save_map
from deformap.testing.roads import road_pair

SMALL = Config().replace(seeds=4, keep=3, iterations=2, pca_dim=16, code_bits=8)


def _run(argv: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("evaluate")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    save_map(d / "q.npz", rp.query)
    save_map(d / "r.npz", rp.reference)
    (d / "small.json").write_text(json.dumps(SMALL.to_dict()))
    for keep in (0, 3, 10):
        with pytest.raises(SystemExit) as info:
            main(["match", str(d / "q.npz"), str(d / "r.npz"), "--config", str(d / "small.json"),
                  "--brute-force", "--method", "multiple", "-o", str(d / f"m{keep}.json"),
                  "--keep-poses", str(keep)])
        assert info.value.code == 0
    return d, rp


def test_match_file_records_its_maps(made) -> None:
    d, rp = made
    payload = json.loads((d / "m10.json").read_text())
    for role, m in (("query", rp.query), ("reference", rp.reference)):
        assert payload[role]["name"] == m.name and payload[role]["poses"] == len(m)
        assert payload[role]["sha256"] == map_content_hash(load_map(d / f"{role[0]}.npz"))


def test_content_hash_ignores_the_file_layout(made, tmp_path) -> None:
    _, rp = made
    save_map(tmp_path / "c.npz", rp.query, compress=True)
    assert map_fingerprint(load_map(tmp_path / "c.npz")) == map_fingerprint(rp.query)
    moved = rp.query.replace(ground_truth=rp.query.ground_truth + np.array([1.0, 0.0, 0.0]))
    assert map_content_hash(moved) != map_content_hash(rp.query)


def test_evaluate_refuses_other_maps_of_the_same_size(made, tmp_path, capsys) -> None:
    d, rp = made
    # Another query map with the same pose count: the same route, seen 90 degrees turned.
    turned = rp.query.replace(ground_truth=se2.compose(np.array([0.0, 0.0, np.pi / 2]), rp.query.ground_truth))
    save_map(tmp_path / "other.npz", turned)
    out = tmp_path / "e.json"
    code, err = _run(["evaluate", d / "m10.json", tmp_path / "other.npz", d / "r.npz", "--json", out], capsys)
    line = err.strip().splitlines()[-1]
    assert code == 2, err
    assert str(d / "m10.json") in line and "query" in line and str(tmp_path / "other.npz") in line
    assert not out.exists()
    # query and reference swapped: refused as well (pose counts differ, named as such)
    code, err = _run(["evaluate", d / "m10.json", d / "r.npz", d / "q.npz", "--json", out], capsys)
    assert code == 2 and "poses" in err


def test_only_the_judgeable_depths_are_reported(made, tmp_path, capsys) -> None:
    d, _ = made
    total = len(json.loads((d / "m3.json").read_text())["hypotheses"])
    assert total > 3, "the fixture needs more hypotheses than poses kept"
    out = tmp_path / "e3.json"
    code, err = _run(["evaluate", d / "m3.json", d / "q.npz", d / "r.npz", "--json", out], capsys)
    assert code == 0, err
    result = json.loads(out.read_text())
    assert set(result["f_measure"]) == {"1", "2"}
    assert result["x_not_judged"] == [5, 10]
    text = " ".join(err.split())
    assert "X = 5, 10 not judged" in text and "--keep-poses 3" in text
    # with all poses kept every depth is judged (a list shorter than X is judged over what there is)
    code, err = _run(["evaluate", d / "m10.json", d / "q.npz", d / "r.npz", "--json", out], capsys)
    assert code == 0 and set(json.loads(out.read_text())["f_measure"]) == {"1", "2", "5", "10"}
    assert "X = " not in err  # every depth judged (the verdict line may say a partial pair is not judged)


def test_nothing_to_judge_is_bad_input(made, tmp_path, capsys) -> None:
    d, _ = made
    out = tmp_path / "e0.json"
    code, err = _run(["evaluate", d / "m0.json", d / "q.npz", d / "r.npz", "--json", out], capsys)
    line = err.strip().splitlines()[-1]
    assert code == 2 and "nothing to judge" in line and "--keep-poses 0" in line
    assert not out.exists()


def test_a_match_file_without_hashes_is_checked_by_pose_count_and_said_so(made, tmp_path, capsys) -> None:
    d, _ = made
    payload = json.loads((d / "m10.json").read_text())
    for role in ("query", "reference"):
        del payload[role]["sha256"]
    (tmp_path / "old.json").write_text(json.dumps(payload))
    code, err = _run(["evaluate", tmp_path / "old.json", d / "q.npz", d / "r.npz", "--json", tmp_path / "e.json"], capsys)
    assert code == 0 and "no content hash" in " ".join(err.split())
