"""Issue 16, finding 6: degenerate input is named, not accepted silently. Every config value is
checked before any work; descriptors that cannot tell places apart are bad input; a bucket cap
that drops every bucket is reported on the terminal with its reason; ``--jobs 0`` and
``bench --build D --run D`` are bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from deformap.cli.app import main
from deformap.config import FLAT_KEYS, Config
from deformap.errors import ConfigError
from deformap.io.map import write_map as save_map
from deformap.testing.roads import road_pair

SMALL = Config().replace(seeds=3, keep=2, iterations=2, pca_dim=16, code_bits=8)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("degenerate")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    save_map(d / "q.npz", rp.query)
    save_map(d / "r.npz", rp.reference)
    same = np.ones_like(rp.reference.descriptors)
    save_map(d / "r_same.npz", rp.reference.replace(descriptors=same))
    (d / "small.json").write_text(json.dumps(SMALL.to_dict()))
    return d, rp


def _run(argv: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


def _last_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert "Traceback" not in err
    return lines[-1]


@pytest.mark.parametrize("field,value,words", [
    ("match_radius_m", float("inf"), "finite"),
    ("match_radius_m", float("nan"), "finite"),
    ("pca_dim", True, "integer"),
    ("seeds", 2.5, "integer"),
    ("top_x", 5, "list"),
    ("top_x", [1, "2"], "integers"),
    ("top_x", [1, False], "integers"),
    ("brute_force_retrieval", 1, "removed"),
    ("loop_sigma_xy_m", "1.0", "number"),
    ("extra", [1], "object"),
    ("extra", {"w": float("inf")}, "JSON values"),
])
def test_config_values_are_checked_before_any_work(files, tmp_path, capsys, field, value, words) -> None:
    d, _ = files
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({**SMALL.to_dict(), field: value}))  # json writes Infinity / NaN as JSON5 does
    out = tmp_path / "m.json"
    code, err = _run(["match", d / "q.npz", d / "r.npz", "-o", out, "--config", cfg], capsys)
    line = _last_line(err)
    assert code == 2, err
    assert str(cfg) in line and f"'{FLAT_KEYS.get(field, field)}'" in line and words in line
    assert not out.exists()
    assert "hypotheses" not in err  # the match never started


def test_config_types_in_python() -> None:
    with pytest.raises(ConfigError, match="'retrieval.pca_dim'"):
        Config().replace(pca_dim=True)
    with pytest.raises(ConfigError, match="'match_radius_m'.*finite"):
        Config().replace(match_radius_m=float("inf"))
    assert Config().replace(match_radius_m=10).match_radius_m == 10  # an integer is a number
    assert Config.from_dict({"top_x": [1, 3]}).top_x == (1, 3)


@pytest.mark.parametrize("command", ["match", "retrieve"])
def test_identical_descriptors_are_bad_input(files, tmp_path, capsys, command) -> None:
    d, _ = files
    out_opt = ["-o", tmp_path / "m.json"] if command == "match" else ["--json", tmp_path / "m.json"]
    for extra in ([], ["--brute-force"]):
        code, err = _run([command, d / "q.npz", d / "r_same.npz", "--config", d / "small.json", *out_opt, *extra], capsys)
        line = _last_line(err)
        assert code == 2, err
        assert str(d / "r_same.npz") in line and "descriptors" in line and "identical" in line
        assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("command", ["match", "retrieve"])
def test_a_cap_that_drops_every_bucket_is_reported(files, tmp_path, capsys, command) -> None:
    d, _ = files
    cfg = tmp_path / "cap0.json"
    # The cap is the paper's hash front-end's: robust (match's default) runs on it too here.
    cfg.write_text(json.dumps({**SMALL.to_dict(), "bucket_cap": 0, "robust_retrieval": None}))
    out_opt = ["-o", tmp_path / "m.json"] if command == "match" else ["--json", tmp_path / "m.json"]
    code, err = _run([command, d / "q.npz", d / "r.npz", "--config", cfg, *out_opt], capsys)
    assert code == 0, err
    text = " ".join(err.split())
    assert "warning:" in text and "bucket_cap=0" in text and "dropped" in text and "no correspondences" in text


def test_a_healthy_match_prints_no_warning(files, tmp_path, capsys) -> None:
    d, _ = files
    code, err = _run(["match", d / "q.npz", d / "r.npz", "--config", d / "small.json", "-o", tmp_path / "m.json"], capsys)
    assert code == 0 and "warning" not in err


@pytest.mark.parametrize("argv,words", [
    (["bench", "--run", "{d}", "--jobs", "0"], "--jobs"),
    (["bench", "--run", "{d}", "--jobs", "-3"], "--jobs"),
    (["bench", "--build", "{d}", "--run", "{d}"], "one step per call"),
    (["bench", "--run", "{d}", "--report", "{d}"], "one step per call"),
    (["bench", "--run", "{d}", "--seed", "3"], "--seed"),
    (["bench", "--build", "{d}", "--resume"], "--resume"),
    (["bench"], "give one of"),
])
def test_bench_usage_is_checked(tmp_path, capsys, argv, words) -> None:
    d = tmp_path / "bench"
    code, err = _run([a.replace("{d}", str(d)) for a in argv], capsys)
    assert code == 2 and words in _last_line(err)
    assert not d.exists()
