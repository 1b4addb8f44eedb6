"""Bad input on the command line, as a user meets it: exit code 2, one line on stderr naming the
file (and field) at fault, and no partial output left behind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deformap import methods
from deformap.atomic import atomic_open, write_json
from deformap.cli.app import main
from deformap.config import Config
from deformap.errors import OutputError
from deformap.io.map import write_map
from deformap.io.match import match_payload
from deformap.testing.correspondences import brute_force
from deformap.testing.roads import road_pair

SMALL = Config().replace(seeds=3, keep=2, iterations=2, pca_dim=16, code_bits=8)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    write_map(d / "q.npz", rp.query)
    write_map(d / "r.npz", rp.reference)
    res = methods.multiple(rp.query, rp.reference, brute_force(rp.query, rp.reference), SMALL)
    write_json(d / "m.json", match_payload(res, SMALL, keep_poses=4))
    (d / "small.json").write_text(json.dumps(SMALL.to_dict()))
    (d / "a_file").write_text("not a folder")
    return d, rp


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


def _one_line_error(err: str) -> str:
    """The last line of stderr, checked to be the one error line (progress output may precede it)."""
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines and lines[-1].startswith("deformap: error: "), err
    assert "Traceback" not in err
    return lines[-1]


def test_unwritable_json_is_bad_input_and_named(files, capsys) -> None:
    d, _ = files
    target = d / "a_file" / "r.json"  # its folder is a file: no one can write there
    code, err = _run(["retrieve", d / "q.npz", d / "r.npz", "--json", target, "--config", d / "small.json"], capsys)
    assert code == 2
    line = _one_line_error(err)
    assert "--json" in line and str(target) in line


def test_unwritable_plot_fails_before_the_match_is_written(files, tmp_path, capsys) -> None:
    d, _ = files
    out = tmp_path / "m.json"
    code, err = _run(["match", d / "q.npz", d / "r.npz", "--method", "naive", "-o", out,
                      "--plot", d / "a_file" / "m.png", "--config", d / "small.json"], capsys)
    assert code == 2
    assert "--plot" in _one_line_error(err)
    assert list(tmp_path.iterdir()) == []  # nothing half-done


def test_unwritable_world_plot_writes_no_maps(files, tmp_path, capsys) -> None:
    d, _ = files
    code, err = _run(["world", "--out", tmp_path / "w", "--plot", d / "a_file" / "w.png"], capsys)
    assert code == 2
    assert "--plot" in _one_line_error(err)
    assert not (tmp_path / "w").exists()


def test_output_folder_under_a_file(files, capsys) -> None:
    d, _ = files
    code, err = _run(["demo", "--tasks", "1", "--out", d / "a_file" / "demo"], capsys)
    assert code == 2
    line = _one_line_error(err)
    assert "--out" in line and "a_file" in line and "is a file" in line


def test_atomic_open_names_the_path_it_cannot_write(files) -> None:
    d, _ = files
    with pytest.raises(OutputError, match="a_file"):
        with atomic_open(d / "a_file" / "x.bin") as handle:
            handle.write(b"x")
    with pytest.raises(OutputError, match="is a folder"):
        with atomic_open(d) as handle:
            handle.write(b"x")


@pytest.mark.parametrize("content, words", [
    ('{"match_radius": 3}', ["unknown", "match_radius"]),
    ('{"match_radius_m": -3}', ["match_radius_m", "-3"]),
    ("{nope", ["not valid JSON"]),
])
def test_bad_config_names_the_file_and_field(files, tmp_path, capsys, content, words) -> None:
    d, _ = files
    cfg = tmp_path / "cfg.json"
    cfg.write_text(content)
    code, err = _run(["retrieve", d / "q.npz", d / "r.npz", "--config", cfg], capsys)
    assert code == 2
    line = _one_line_error(err)
    assert str(cfg) in line
    for word in words:
        assert word in line


def _edited_match(d: Path, tmp_path: Path, edit) -> Path:
    payload = json.loads((d / "m.json").read_text())
    edit(payload["hypotheses"][0])
    out = tmp_path / "edited.json"
    out.write_text(json.dumps(payload))
    return out


def test_evaluate_rejects_correspondences_outside_the_reference(files, tmp_path, capsys) -> None:
    d, rp = files
    m = _edited_match(d, tmp_path, lambda h: h["correspondences"].__setitem__(3, len(rp.reference) + 7))
    code, err = _run(["evaluate", m, d / "q.npz", d / "r.npz", "--json", tmp_path / "e.json"], capsys)
    assert code == 2
    line = _one_line_error(err)
    assert str(m) in line and "'correspondences'[3]" in line and str(len(rp.reference) + 7) in line
    assert not (tmp_path / "e.json").exists()


def test_evaluate_rejects_a_reference_of_another_size(files, tmp_path, capsys) -> None:
    d, rp = files
    other = tmp_path / "longer.npz"
    write_map(other, rp.query)  # a map of another size given as the reference
    code, err = _run(["evaluate", d / "m.json", d / "q.npz", other, "--json", tmp_path / "e.json"], capsys)
    assert code == 2
    line = _one_line_error(err)
    assert str(d / "m.json") in line and str(other) in line and "merged_poses.reference" in line
    assert not (tmp_path / "e.json").exists()


@pytest.mark.parametrize("command", ["retrieve", "match"])
def test_descriptor_sizes_that_differ_name_both_files(files, tmp_path, capsys, command) -> None:
    d, rp = files
    short = tmp_path / "short.npz"
    write_map(short, rp.reference.replace(descriptors=np.ascontiguousarray(rp.reference.descriptors[:, :20])))
    argv = [command, d / "q.npz", short, "--config", d / "small.json"]
    argv += ["-o", tmp_path / "m.json"] if command == "match" else ["--json", tmp_path / "r.json"]
    code, err = _run(argv, capsys)
    assert code == 2
    line = _one_line_error(err)
    assert str(d / "q.npz") in line and str(short) in line and "'descriptors'" in line
    assert f"{rp.query.descriptor_dim}-d" in line and "20-d" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.npz"]
