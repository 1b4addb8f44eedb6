"""Issue 16, finding 1: what an output path names decides how it is written, and no output may
overwrite an input. Symlinks are written through, character devices and FIFOs directly, other
special files refused; the figure format follows the extension; stale temporary files of our
writers are removed by the next write into their folder."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from deformap.atomic import TEMP_MARK, atomic_open, clean_stale_temporaries, write_json
from deformap.cli.app import main
from deformap.config import Config
from deformap.errors import OutputError
from deformap.io.map import write_map as save_map
from deformap.testing.roads import road_pair

SMALL = Config().replace(seeds=3, keep=2, iterations=2, pca_dim=16, code_bits=8)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("outputs")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    save_map(d / "q.npz", rp.query)
    save_map(d / "r.npz", rp.reference)
    (d / "small.json").write_text(json.dumps(SMALL.to_dict()))
    return d, rp


def _run(argv: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_symlink_is_written_through(tmp_path) -> None:
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target.name)  # a relative link, as users make them
    write_json(link, {"a": 1})
    assert link.is_symlink(), "the link itself must stay a link"
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "real.json"]


def test_dangling_symlink_creates_its_target(tmp_path) -> None:
    link = tmp_path / "link.json"
    link.symlink_to(tmp_path / "new.json")
    write_json(link, [1])
    assert link.is_symlink() and json.loads((tmp_path / "new.json").read_text()) == [1]


def test_fifo_is_written_directly(tmp_path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    write_json(fifo, {"through": "the pipe"})
    reader.join(timeout=10)
    if reader.is_alive():  # the pipe was never written (a writer that replaced it): release the reader
        if stat.S_ISFIFO(os.stat(fifo).st_mode):
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail("nothing was written to the FIFO")
    assert json.loads(got[0]) == {"through": "the pipe"}
    assert stat.S_ISFIFO(os.stat(fifo).st_mode), "the FIFO must not be replaced by a file"


def test_character_device_is_written_directly(tmp_path) -> None:
    """A private null-device node (needs root to create): replacing it would replace a device."""
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("creating a device node needs root")
    write_json(node, {"x": 1})
    assert stat.S_ISCHR(os.stat(node).st_mode)


def test_standard_output_device_is_accepted_by_the_cli_checks(capsys) -> None:
    from deformap.cli.common import check_output_file

    if not Path("/dev/null").exists():
        pytest.skip("no null device")
    check_output_file(Path("/dev/null"), "--out")  # no probe file in /dev: only write permission counts


def test_socket_is_refused(tmp_path) -> None:
    path = tmp_path / "s.sock"
    with socket.socket(socket.AF_UNIX) as s:
        s.bind(str(path))
        with pytest.raises(OutputError, match="socket"):
            with atomic_open(path, "w") as handle:
                handle.write("x")
        assert stat.S_ISSOCK(os.stat(path).st_mode)


def test_existing_file_keeps_its_permissions(tmp_path) -> None:
    target = tmp_path / "a.json"
    target.write_text("{}")
    os.chmod(target, 0o640)
    write_json(target, {})
    assert stat.S_IMODE(os.stat(target).st_mode) == 0o640


def test_stale_temporaries_are_cleaned_and_live_ones_kept(tmp_path) -> None:
    stale = tmp_path / f".world.json.{TEMP_MARK}-{_dead_pid()}-abc123.tmp"
    live = tmp_path / f".other.json.{TEMP_MARK}-{os.getpid()}-xyz789.tmp"
    foreign = tmp_path / ".notes.txt.tmp"  # not one of ours: never touched
    for p in (stale, live, foreign):
        p.write_text("partial")
    assert clean_stale_temporaries(tmp_path) == [stale]
    assert live.exists() and foreign.exists()


def test_next_world_run_cleans_a_killed_runs_temporary(tmp_path, capsys) -> None:
    """A world run killed with SIGKILL leaves its hidden temporary; the next run in that folder removes it."""
    out = tmp_path / "world"
    out.mkdir()
    leftover = out / f".01.npz.{TEMP_MARK}-{_dead_pid()}-k1ll3d.tmp"
    leftover.write_bytes(b"half a map")
    code, err = _run(["world", "--out", out, "--descriptor-dim", 8], capsys)
    assert code == 0, err
    assert not leftover.exists()
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize("option,which", [("-o", "q.npz"), ("-o", "r.npz"), ("--plot", "q.npz"), ("-o", "small.json")])
def test_output_equal_to_an_input_is_bad_input(files, tmp_path, capsys, option, which) -> None:
    d, _ = files
    before = (d / which).read_bytes()
    argv = ["match", d / "q.npz", d / "r.npz", "--config", d / "small.json", "-o", tmp_path / "m.json"]
    if option == "-o":
        argv[-1] = d / which
    else:
        argv += ["--plot", d / which.replace(".npz", ".png")]
        (d / which.replace(".npz", ".png")).unlink(missing_ok=True)
        os.symlink(d / which, d / which.replace(".npz", ".png"))  # the same file under a figure name
    code, err = _run(argv, capsys)
    assert code == 2, err
    line = err.strip().splitlines()[-1]
    assert line.startswith("deformap: error: ") and "input" in line and str(d / which) in line
    assert (d / which).read_bytes() == before
    if option == "--plot":
        (d / which.replace(".npz", ".png")).unlink()


def test_the_two_outputs_must_differ(files, tmp_path, capsys) -> None:
    d, _ = files
    code, err = _run(["match", d / "q.npz", d / "r.npz", "-o", tmp_path / "x.png", "--plot", tmp_path / "x.png"], capsys)
    assert code == 2 and "--plot" in err


@pytest.mark.parametrize("suffix,magic", [(".png", b"\x89PNG"), (".pdf", b"%PDF"), (".svg", b"<?xml")])
def test_figure_format_follows_the_extension(files, tmp_path, suffix, magic) -> None:
    from deformap.plotting.matching import plot_match

    _, rp = files
    path = tmp_path / f"fig{suffix}"
    plot_match(path, rp.query, rp.reference, rp.query.ground_truth, rp.reference.ground_truth,
               [[0, 0]], "format check")
    assert path.read_bytes()[:len(magic)] == magic


@pytest.mark.parametrize("name", ["fig.jpg", "fig", "fig.png.bak"])
def test_unknown_figure_format_is_bad_input_before_any_work(files, tmp_path, capsys, name) -> None:
    d, _ = files
    out = tmp_path / "m.json"
    code, err = _run(["match", d / "q.npz", d / "r.npz", "-o", out, "--plot", tmp_path / name], capsys)
    assert code == 2 and "--plot" in err and "format" in err
    assert not out.exists()
    code, err = _run(["world", "--out", tmp_path / "w", "--plot", tmp_path / name], capsys)
    assert code == 2 and not (tmp_path / "w").exists()
