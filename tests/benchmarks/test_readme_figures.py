"""Issue 25, finding 8: the README's quoted figures are what their commands print on the current
code (benchmarks/readme_figures.py; regenerate a stale block with its ``--write``)."""

from __future__ import annotations

import pytest


def test_a_block_is_found_and_replaced_between_its_markers(benchmark_script) -> None:
    figures = benchmark_script("readme_figures")
    text = "intro\n<!-- figures: demo (cmd) -->\nold 1\n<!-- end figures: demo -->\nafter\n"
    assert {"demo": "old 1\n"} == {m["name"]: m["body"] for m in figures.MARKER.finditer(text)}
    assert figures.replace_block(text, "demo", "new 2\n") == text.replace("old 1", "new 2")
    assert figures.replace_block(text, "other", "x\n") == text


def test_a_figure_moved_by_one_unit_of_its_last_digit_is_current_and_more_is_not(benchmark_script) -> None:
    same = benchmark_script("readme_figures").same_figures
    line = "rmse 2.789087 m (467 poses); F@1 0.997\n"
    assert same(line, line)
    assert same(line, "rmse 2.789088 m (467 poses); F@1 0.997\n")  # another machine's last digit
    assert same(line, "rmse 2.789086 m (467 poses); F@1 0.998\n")
    assert same("0.999999", "1.000000")  # one unit across the carry
    assert not same(line, "rmse 2.789089 m (467 poses); F@1 0.997\n")  # two units
    assert not same(line, "rmse 2.789087 m (468 poses); F@1 0.997\n")  # a whole number
    assert not same(line, "rmse 2.789087 m (467 poses); F@1 0.9970\n")  # another precision
    assert not same(line, "rmse 2.789087 m (467 poses); P@1 0.997\n")  # the words
    assert not same("-0.001", "0.001")


def test_every_runner_has_its_block_in_its_file(benchmark_script) -> None:
    figures = benchmark_script("readme_figures")
    for name, (path, _) in figures.RUNNERS.items():
        assert name in figures.blocks(path), f"{path.name}: no figure block {name}"


@pytest.mark.slow
def test_readme_figures_are_current(benchmark_script, capsys) -> None:
    pytest.importorskip("evo")
    figures = benchmark_script("readme_figures")
    if not (figures.KITTI / "poses" / "00.txt").is_file():
        pytest.skip("shared KITTI poses absent")
    code = figures.main(["--check"])
    assert code == 0, capsys.readouterr().out + "\nregenerate: python benchmarks/readme_figures.py --write"
