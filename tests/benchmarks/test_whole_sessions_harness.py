"""benchmarks/whole_sessions.py, the research harness of the whole-session matcher: its summary
reads the verdict's truth that deformap.session_evaluation judged for each pair."""

from __future__ import annotations


def _row(q: str, r: str, sharing: str, verdict: str, f1: float, wrong: bool, missed: bool) -> dict:
    matched = verdict == "match"
    query = {"dead_reckoning": 10.0, **({"after": 12.0} if matched else {})}
    reference = {"dead_reckoning": 10.0, **({"after": 10.5} if matched else {})}
    return {"query": q, "reference": r, "sharing": sharing, "verdict": verdict, "f1": f1, "p1": f1,
            "wrong_match": wrong, "missed_match": missed, "true_seeds": 1, "seeds": 10,
            "ate_m": {"query": query, "reference": reference},
            "wall_s": 2.0, "cpu_s": 3.0}


def test_the_summary_by_hand(benchmark_script) -> None:
    # Four pairs: a right match (F@1 .9) and a missed match on shared streets, a wrong match
    # between sessions sharing no street, a "no match" on a partial pair. Mean F@1 over the two
    # sharing pairs (.9 + 0) / 2; the two matched queries went 10 -> 12 m, worse by more than 1 m,
    # their references 10 -> 10.5 m, not.
    summarise = benchmark_script("whole_sessions").summarise
    rows = [_row("01", "03", "shares", "match", 0.9, False, False),
            _row("03", "01", "shares", "no match", 0.0, False, True),
            _row("01", "s04", "none", "match", 0.0, True, False),
            _row("s04", "01", "some", "no match", 0.0, False, False)]
    s = summarise(rows)
    assert (s["pairs"], s["pairs_sharing"], s["mean_f1_sharing"]) == (4, 2, 0.45)
    assert (s["wrong"], s["missed"], s["no_street_said_match"]) == (["01->s04"], ["03->01"], 1)
    assert s["ate_worse_by_1m"] == ["01->03 query 10.0->12.0", "01->s04 query 10.0->12.0"]
    assert s["mean_ate_query_after"] == 12.0 and s["mean_ate_reference_after"] == 10.5
    assert s["seed_recall_sharing"] == "2/2" and s["median_wall_s_built_in"] == 2.0
