"""``deformap retrieve``: output keys, precisions, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from deformap.cli.app import main
from deformap.config import Config
from deformap.io.map import write_map
from deformap.testing.retrieval_data import planted_maps

SPEC_KEYS = {"queries", "queries_with_candidates", "correspondences", "seeds", "buckets_probed",
             "candidates_compared", "buckets_dropped", "correspondence_precision", "seed_precision"}


@pytest.fixture(scope="module")
def map_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    folder = tmp_path_factory.mktemp("maps")
    query, reference, _ = planted_maps(n_query=30, n_reference=300, dim=160, noise=0.01, seed=3)
    write_map(folder / "q.npz", query)
    write_map(folder / "r.npz", reference)
    write_map(folder / "q_nogt.npz", query.replace(ground_truth=None))
    return folder / "q.npz", folder / "r.npz", folder / "q_nogt.npz"


def _run(args: list[str]) -> int:
    with pytest.raises(SystemExit) as info:
        main(args)
    return int(info.value.code)


def test_retrieve_writes_the_spec_keys(map_files: tuple, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    query, reference, _ = map_files
    out = tmp_path / "sub" / "retrieval.json"
    assert _run(["retrieve", str(query), str(reference), "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert SPEC_KEYS <= set(payload)
    assert payload["queries"] == 30 and payload["buckets_probed"] == 30 * 21
    assert payload["config"] == Config().to_dict() and payload["seed"] is None
    assert payload["method"] == "paper" and payload["front_end"] == "paper"
    # All of C, sorted by distance, and the time split.
    assert len(payload["pairs"]) == payload["correspondences"] == len(payload["distances"])
    assert payload["distances"] == sorted(payload["distances"])
    assert [p[:2] for p in payload["seeds"]] == payload["pairs"][:10]
    assert payload["seconds_fit"] > 0.0 and payload["seconds_search"] > 0.0
    assert payload["seconds_fit"] + payload["seconds_search"] <= payload["seconds"]
    # Planted duplicates sit 1 m from their query in ground truth and are the nearest images.
    assert payload["seed_precision"] == 1.0
    assert 0.0 < payload["correspondence_precision"] <= 1.0
    assert len(payload["seeds"]) == 10 and all(len(s) == 3 for s in payload["seeds"])
    err = capsys.readouterr().err
    assert "query images with candidates" in err and "seeds within 10 m" in err
    assert not list(out.parent.glob(".*.tmp"))  # atomic write left no temporary behind


def test_brute_force_and_no_ground_truth(map_files: tuple, tmp_path: Path) -> None:
    _, reference, query_nogt = map_files
    out = tmp_path / "bf.json"
    assert _run(["retrieve", str(query_nogt), str(reference), "--brute-force", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert payload["correspondence_precision"] is None and payload["seed_precision"] is None
    assert payload["candidates_compared"] == 30 * 300 and payload["correspondences"] == 300
    assert payload["method"] == "exact" and payload["config"]["retrieval"]["front_end"] == "exact"
    again = tmp_path / "exact.json"
    assert _run(["retrieve", str(query_nogt), str(reference), "--retrieval", "exact", "--json", str(again)]) == 0
    assert json.loads(again.read_text())["pairs"] == payload["pairs"]


def test_bad_input_exits_2_with_one_line(map_files: tuple, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    query, reference, _ = map_files
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"pca_dim": 500}))
    assert _run(["retrieve", str(query), str(reference), "--config", str(config)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fewer than pca_dim=500" in err[0]
    assert _run(["retrieve", str(tmp_path / "missing.npz"), str(reference)]) == 2
