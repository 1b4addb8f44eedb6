"""benchmarks/merge.py's table cells for the mean ATE over linked sessions, with and without any."""

from __future__ import annotations

def test_the_means_cells_with_linked_sessions_and_without_any(benchmark_script) -> None:
    means = benchmark_script("merge")._means
    # Hand-checked: after 12 against ceiling 8 is 1.50, against the street ceiling 10 is 1.20.
    cells = means({"dead_reckoning": 20.0, "after": 12.0, "after_component": 14.0, "ceiling": 8.0,
                   "ceiling_streets": 10.0})
    assert cells == "20.0 / 12.0 / 14.0 / 8.0 / 10.0 | 1.50 | 1.20"
    # A merge that links no session (every pair "no match") has no mean: dashes, no NaN.
    empty = means(dict.fromkeys(("dead_reckoning", "after", "after_component", "ceiling", "ceiling_streets")))
    assert empty.startswith("- (no session linked)") and "nan" not in empty
