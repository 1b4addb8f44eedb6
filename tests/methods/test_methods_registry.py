"""The method registry: names in registration order, unknown names are bad input, and a method
registered from outside the package shows up in `deformap match --help`, a benchmark run and its
report without any other file changing."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from deformap.cli.app import main
from deformap.errors import InputError
from deformap.methods import get_method, method_names, naive, register_method, run_method, unregister_method

THROWAWAY = "reversed-naive"


@pytest.fixture()
def throwaway() -> Iterator[str]:
    """A method registered for one test: naive's seeds in reverse order."""

    @register_method(THROWAWAY, "naive's seeds in reverse order (test only)")
    def reversed_naive(query, reference, retrieval, config=None):  # noqa: ANN001, ANN202
        ranked = naive(query, reference, retrieval, config)
        return type(ranked)(method=THROWAWAY, hypotheses=ranked.hypotheses[::-1], seconds=ranked.seconds)

    try:
        yield THROWAWAY
    finally:
        unregister_method(THROWAWAY)


def test_paper_methods_registered_in_order() -> None:
    assert method_names()[:3] == ("naive", "single", "multiple")
    for name in method_names():
        spec = get_method(name)
        assert spec.name == name and callable(spec.function)
        assert spec.description and "\n" not in spec.description


def test_unknown_method_is_bad_input_listing_the_registered_ones() -> None:
    with pytest.raises(InputError, match="naive, single, multiple.*'best'"):
        get_method("best")
    with pytest.raises(InputError):
        run_method("best", None, None, None)  # type: ignore[arg-type]


def test_registering_twice_or_a_bad_name_is_refused(throwaway: str) -> None:
    with pytest.raises(ValueError, match="already registered"):
        register_method(throwaway, "again")
    with pytest.raises(ValueError):
        register_method("Has Space", "bad name")


def test_throwaway_method_in_help_benchmark_and_report(throwaway: str, circuit_bench: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["match", "--help"])
    assert info.value.code == 0
    help_text = " ".join(capsys.readouterr().out.split())
    assert throwaway in help_text and "reverse order (test only)" in help_text

    bench = tmp_path / "bench"
    shutil.copytree(circuit_bench, bench)
    with pytest.raises(SystemExit) as info:
        main(["bench", "--run", str(bench), "--jobs", "1"])
    assert info.value.code == 0
    task_result = json.loads(next((bench / "tasks").iterdir()).read_text())
    assert list(task_result["methods"]) == list(method_names())
    results = json.loads((bench / "results.json").read_text())
    for scenario in results["scenarios"].values():
        assert throwaway in scenario["methods"]
    report = (bench / "report.md").read_text()
    assert f"| {throwaway} |" in report
