"""benchmarks/merge.py's table cells for the mean ATE over linked sessions, with and without any,
and its sessions made worse."""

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


def test_sessions_worse_than_dead_reckoning_and_than_both_it_and_the_ceiling(benchmark_script) -> None:
    worse = benchmark_script("merge").worse_sessions
    # Hand-checked: a 10 -> 12 m (ceiling 15) is worse than dead reckoning by 2 m, not than both;
    # b 10 -> 17 m (ceiling 15) worse than both by 2 m; c 10 -> 11 m exactly 1 m worse (neither);
    # d 20 -> 5 m better.
    ate = {"a": {"dead_reckoning": 10.0, "after": 12.0, "ceiling": 15.0},
           "b": {"dead_reckoning": 10.0, "after": 17.0, "ceiling": 15.0},
           "c": {"dead_reckoning": 10.0, "after": 11.0, "ceiling": 4.0},
           "d": {"dead_reckoning": 20.0, "after": 5.0, "ceiling": 4.0}}
    assert worse(ate) == (["a", "b"], ["b"])
