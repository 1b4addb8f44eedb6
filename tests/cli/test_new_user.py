"""Issue 25: what a new user hit. One test (or a few) per finding: inputs never overwritten,
/dev/stdout through a pipe, codes of identical descriptors, messages, output folders and
scheduler addresses, match's stages, resuming a finished benchmark, and what ``make demo``
installs."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.cli.app import main
from deformap.config import Config
from deformap.errors import InputError
from deformap.io import tum
from deformap.io.descriptors import DescriptorSet, write_descriptors
from deformap.io.map import write_map
from deformap.testing.retrieval_data import random_descriptors
from deformap.testing.roads import road_pair

REPO = Path(__file__).resolve().parents[2]
SMALL = Config().replace(seeds=3, keep=2, iterations=2, pca_dim=16, code_bits=8)


def _run(argv: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


def _poses(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    motion = np.column_stack([np.full(n - 1, 1.0), np.zeros(n - 1), rng.normal(0, 0.1, n - 1)])
    return se2.integrate(motion, start=(0.0, 0.0, 0.0))


@pytest.fixture()
def own_data(tmp_path: Path) -> Path:
    """A TUM trajectory of 12 poses, a folder of 12 images and a list file naming them."""
    from PIL import Image

    rng = np.random.default_rng(3)
    tum.write_tum(tmp_path / "p.tum", _poses(12), 100.0 + 0.1 * np.arange(12))
    (tmp_path / "img").mkdir()
    for k in range(12):
        Image.fromarray((rng.random((32, 64, 3)) * 255).astype(np.uint8)).save(tmp_path / "img" / f"{k:06d}.png")
    (tmp_path / "list.txt").write_text("".join(f"img/{k:06d}.png\n" for k in range(12)))
    return tmp_path


@pytest.fixture(scope="module")
def maps(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("maps")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    write_map(d / "q.npz", rp.query)
    write_map(d / "r.npz", rp.reference)
    (d / "small.json").write_text(json.dumps(SMALL.to_dict()))
    return d


# -- 1. no output overwrites an input ---------------------------------------------------------

def test_features_refuses_to_write_over_an_image_of_its_input_folder(own_data: Path, capsys) -> None:
    image = own_data / "img" / "000001.png"
    before = image.read_bytes()
    code, err = _run(["features", own_data / "img", "-o", image], capsys)
    assert code == 2 and err.count("\n") == 1
    assert "is the input IMAGES" in err and "000001.png" in err
    assert image.read_bytes() == before


@pytest.mark.parametrize("images, output", [("list.txt", "list.txt"), ("img", "img/000007.png"),
                                            ("list.txt", "img/000003.png")])
def test_import_refuses_to_write_over_its_image_list_or_an_image(own_data: Path, capsys, images: str,
                                                                 output: str) -> None:
    before = (own_data / output).read_bytes()
    code, err = _run(["import", own_data / "p.tum", "--images", own_data / images, "-o", own_data / output], capsys)
    assert code == 2 and "is the input --images" in err
    assert (own_data / output).read_bytes() == before


def test_the_input_label_does_not_repeat_the_path(own_data: Path, capsys) -> None:
    code, err = _run(["features", own_data / "list.txt", "-o", own_data / "list.txt"], capsys)
    assert code == 2 and err.count("list.txt") == 2  # the output's name, then the input's: once each


# -- 2. /dev/stdout through a pipe --------------------------------------------------------------

@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc/self/fd")
def test_a_link_to_a_pipe_is_written_directly() -> None:
    from deformap.atomic import write_json

    read_end, write_end = os.pipe()
    try:
        # /dev/stdout of a piped command is this: a link to /proc/self/fd/N, which names "pipe:[...]"
        write_json(f"/proc/self/fd/{write_end}", {"through": "a pipe"})
    finally:
        os.close(write_end)
    with os.fdopen(read_end) as handle:
        assert json.loads(handle.read()) == {"through": "a pipe"}


@pytest.mark.skipif(not Path("/dev/stdout").exists(), reason="needs /dev/stdout")
def test_match_and_evaluate_write_json_into_a_piped_stdout(maps: Path) -> None:
    cmd = [sys.executable, "-m", "deformap"]
    matched = subprocess.run([*cmd, "match", maps / "q.npz", maps / "r.npz", "-o", "/dev/stdout",
                              "--config", maps / "small.json"], capture_output=True, text=True, timeout=300)
    assert matched.returncode == 0, matched.stderr
    payload = json.loads(matched.stdout)
    assert payload["hypotheses"]
    (maps / "m.json").write_text(matched.stdout)
    judged = subprocess.run([*cmd, "evaluate", maps / "m.json", maps / "q.npz", maps / "r.npz", "--json",
                             "/dev/stdout"], capture_output=True, text=True, timeout=300)
    assert judged.returncode == 0, judged.stderr
    assert "config" in json.loads(judged.stdout)


# -- 3. identical descriptors, identical codes ---------------------------------------------------

def test_copies_of_one_image_share_one_code_in_any_batch() -> None:
    from deformap.retrieval.paper import fit_codes

    reference = random_descriptors(400, 160, np.random.default_rng(4))
    reference[:150] = reference[0]  # 150 copies of one image, as in test_cap_drops_a_bucket_...
    projection, codes = fit_codes(reference, Config())
    assert np.unique(codes[:150]).size == 1, "the copies' bucket is split"
    for rows in (reference[:1], reference[149:152], reference[::-1]):
        alone = projection.encode(rows)
        copies = (rows == reference[0]).all(axis=1)
        assert np.all(alone[copies] == codes[0])


def test_a_row_projects_alike_alone_and_in_a_batch() -> None:
    from deformap.retrieval.pca import fit_pca

    x = random_descriptors(400, 160, np.random.default_rng(4))
    pca = fit_pca(x, 20)
    batch = pca.transform(x)
    singles = np.concatenate([pca.transform(x[i:i + 1]) for i in range(0, 400, 37)])
    step = np.spacing(np.abs(batch[::37]).max())
    assert np.abs(singles - batch[::37]).max() <= step  # at most one float32 step, whatever the kernel


def test_a_threshold_keeps_a_margin_from_every_reference_value() -> None:
    from deformap.retrieval.codes import median_split

    rng = np.random.default_rng(0)
    copy = np.float32(0.25)
    # 150 copies whose projections rounded apart by one float32 step, in the middle of 400 values
    jittered = np.where(rng.random(150) < 0.5, copy, np.nextafter(copy, np.float32(1)))
    values = np.concatenate([rng.uniform(-1, 0.2, 125), jittered, rng.uniform(0.3, 1, 125)]).astype(np.float32)
    t = median_split(values[:, None])[0]
    bits = values > t
    assert bits[125:275].all() or not bits[125:275].any(), "the copies were split between two codes"
    for moved in (np.nextafter(values, np.float32(-np.inf)), np.nextafter(values, np.float32(np.inf))):
        np.testing.assert_array_equal(moved > t, bits)  # one rounding step never flips a bit


def _descriptor_file(path: Path, names: tuple[str, ...]) -> None:
    rng = np.random.default_rng(1)
    write_descriptors(path, DescriptorSet(rng.random((len(names), 6), dtype=np.float32), names))


# -- 4. messages name real options, plain numbers, the right extra and file ----------------------

def test_no_image_in_tolerance_names_the_tolerance_option(tmp_path: Path, capsys) -> None:
    tum.write_tum(tmp_path / "p.tum", _poses(10), 100.0 + 0.1 * np.arange(10))
    names = tuple(f"{500 + k}.png" for k in range(10))  # image times 500 s and on: far from every pose
    _descriptor_file(tmp_path / "d.npz", names)
    code, err = _run(["import", tmp_path / "p.tum", "--descriptors", tmp_path / "d.npz", "--match-images", "time",
                      "-o", tmp_path / "m.npz"], capsys)
    assert code == 2 and "--tolerance" in err and "--image-tolerance" not in err


def test_time_messages_show_plain_numbers(tmp_path: Path, capsys) -> None:
    (tmp_path / "p.tum").write_text("0.1 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n0.3 2 0 0 0 0 0 1\n")
    _descriptor_file(tmp_path / "d.npz", ("0.1.png", "0.2.png", "0.3.png"))
    code, err = _run(["import", tmp_path / "p.tum", "--descriptors", tmp_path / "d.npz", "-o",
                      tmp_path / "m.npz"], capsys)
    assert code == 2 and "not increasing: 0.1 after 0.1" in err and "np.float64" not in err


def test_a_pth_model_without_torch_names_the_cnn_torch_extra(tmp_path: Path, monkeypatch) -> None:
    from deformap.features.extract import make_extractor

    (tmp_path / "w.pth").write_bytes(b"weights")
    monkeypatch.setitem(sys.modules, "torch", None)  # as on a machine without PyTorch
    with pytest.raises(InputError, match=r"deformap\[cnn-torch\]"):
        make_extractor(tmp_path / "w.pth")


def test_a_missing_model_file_is_no_such_file_whatever_its_runtime(tmp_path: Path, monkeypatch) -> None:
    from deformap.features.extract import make_extractor

    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    monkeypatch.setitem(sys.modules, "torch", None)
    for name in ("none.onnx", "none.pth"):
        with pytest.raises(InputError, match="no such file"):
            make_extractor(tmp_path / name)


def test_an_npz_model_is_not_taken_for_pytorch_weights(tmp_path: Path) -> None:
    from deformap.features.extract import make_extractor

    np.savez(tmp_path / "model.npz", w=np.zeros(3))
    with pytest.raises(InputError, match="not a model file") as info:
        make_extractor(tmp_path / "model.npz")
    assert "PyTorch: pip install" not in str(info.value)


# -- 5. output folders, scheduler addresses, one line per error ----------------------------------

def test_import_refuses_an_output_in_missing_folders(own_data: Path, capsys) -> None:
    code, err = _run(["import", own_data / "p.tum", "--images", own_data / "img", "-o",
                      own_data / "nodir" / "sub" / "x.npz"], capsys)
    assert code == 2 and "nodir" in err and err.count("\n") == 1
    assert not (own_data / "nodir").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])  # closed again: nothing listens there


def test_a_scheduler_address_with_nothing_listening_is_one_line(maps: Path, tmp_path: Path, capsys) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    code, err = _run(["merge", maps / "q.npz", maps / "r.npz", "-o", tmp_path / "merged", "--scheduler", address],
                     capsys)
    assert code == 2 and err.count("\n") == 1 and address in err and "no Dask scheduler answers" in err
    assert not (tmp_path / "merged" / "merge.json").exists()


def test_no_empty_line_before_an_error(tmp_path: Path, capsys) -> None:
    (tmp_path / "bad").mkdir()
    for name in ("a.png", "b.png"):
        (tmp_path / "bad" / name).write_text("not an image")
    code, err = _run(["features", tmp_path / "bad", "-o", tmp_path / "d.npz", "--no-cache"], capsys)
    assert code == 2 and err.startswith("deformap: error:"), repr(err[:80])
    code, err = _run(["bench", "--run", tmp_path / "no-such-run"], capsys)
    assert code == 2 and err.startswith("deformap: error:"), repr(err[:80])


# -- 6. match shows its stages ------------------------------------------------------------------

def test_match_shows_retrieval_seeds_and_solves_and_q_silences_them(maps: Path, tmp_path: Path, capsys) -> None:
    code, err = _run(["match", maps / "q.npz", maps / "r.npz", "-o", tmp_path / "m.json", "--config",
                      maps / "small.json"], capsys)
    assert code == 0
    for stage in ("retrieval:", "seeds:", "solves:"):
        assert stage in err, err
    code, quiet = _run(["match", maps / "q.npz", maps / "r.npz", "-o", tmp_path / "m.json", "-q", "--config",
                        maps / "small.json"], capsys)
    assert code == 0 and not any(stage in quiet for stage in ("retrieval:", "seeds:", "solves:"))


def test_the_library_tells_a_listener_of_each_stage() -> None:
    from deformap import progress
    from deformap.matching import match

    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    told: dict[str, int] = {}
    with progress.listening(lambda stage, n: told.__setitem__(stage, told.get(stage, 0) + n)):
        outcome = match(rp.query, rp.reference, "multiple", SMALL)
    assert told["retrieval"] == len(outcome.retrieval.pairs)
    assert told["seeds"] == len(outcome.retrieval.seeds)
    assert told["solves"] == outcome.ranked.solves > 0


# -- 7. resuming a finished benchmark draws no figure again ---------------------------------------

def test_a_report_redraws_only_figures_whose_inputs_changed(circuit_bench: Path, tmp_path: Path) -> None:
    from deformap.experiment.report import write_report
    from deformap.experiment.run import run_benchmark, task_file

    bench = tmp_path / "bench"
    shutil.copytree(circuit_bench, bench)
    run_benchmark(bench, jobs=1)
    first = write_report(bench)
    figures = {key: bench / name for key, name in first["figures"].items()}

    def stamps() -> dict[str, tuple[int, int]]:
        return {k: (p.stat().st_ino, p.stat().st_mtime_ns) for k, p in figures.items()}

    drawn = stamps()
    again = write_report(bench)
    assert again["figures"] == first["figures"]
    assert stamps() == drawn, "a figure was drawn again though nothing changed"
    # One task's result changes: its scenario's per-task figure and the gallery's inputs change.
    ids = [t["id"] for t in json.loads((bench / "manifest.json").read_text())["tasks"]]
    path = task_file(bench, ids[0])
    result = json.loads(path.read_text())
    method = next(iter(result["methods"]))
    result["methods"][method]["f_measure"]["1"] = 0.5 if result["methods"][method]["f_measure"]["1"] != 0.5 else 0.25
    path.write_text(json.dumps(result))
    write_report(bench)
    changed = {k for k, v in stamps().items() if v != drawn[k]}
    assert f"per_task_{result['task']['scenario']}" in changed
    figures[next(iter(figures))].unlink()  # a deleted figure is drawn again
    write_report(bench)
    assert all(p.is_file() for p in figures.values())


# -- 9. make demo installs what the demo needs ----------------------------------------------------

@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_make_demo_installs_no_test_extras(tmp_path: Path) -> None:
    shutil.copy(REPO / "Makefile", tmp_path / "Makefile")
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAKE")}
    demo = subprocess.run(["make", "-n", "demo"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=60)
    assert demo.returncode == 0, demo.stderr
    installs = [line for line in demo.stdout.splitlines() if "pip install" in line and "-e" in line]
    assert installs and all("test" not in line and "dask" not in line and "bench" not in line for line in installs)
    test = subprocess.run(["make", "-n", "test"], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=60)
    assert any("pip install" in line and "test" in line for line in test.stdout.splitlines())
