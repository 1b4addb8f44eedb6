"""The whole-session benchmark (deformap.experiment.whole_sessions): its summary on hand-made pair
results, and a build, run and resume on a small world."""

from __future__ import annotations

import json

import pytest

from deformap.experiment import whole_sessions as ws


def _pair(street: str, verdict: str, p1: float | None, f1: float, dead: float, after: float | None,
          ceiling: float | None, true_seeds: int = 1, f_ceiling: float | None = None,
          p_ceiling: float | None = None) -> dict:
    from deformap.session_evaluation import judge_verdict

    judged = judge_verdict(verdict, street, p1)
    both = (lambda v: None if v is None else {"query": v, "reference": v})
    return {"street": street, "pair": {}, "ate_dead_reckoning_m": both(dead), "ate_ceiling_m": both(ceiling),
            "f_at_1_ceiling": f_ceiling, "p_at_1_ceiling": p_ceiling,
            "methods": {"m": {"verdict": verdict, "verdict_truth": judged.to_dict(), "p_at_1": p1,
                              "f_at_1": f1 if verdict == "match" else 0.0, "f_at_1_top": f1,
                              "seed_recall": 1.0 if true_seeds else 0.0, "ate_after_m": both(after),
                              "seconds": 2.0}}}


def test_summary_by_hand() -> None:
    results = [
        _pair("shares a street", "match", 0.9, 0.8, dead=10.0, after=8.0, ceiling=4.0),
        _pair("shares a street", "no match", None, 0.0, dead=10.0, after=None, ceiling=4.0, true_seeds=0),
        _pair("shares a street", "match", 0.3, 0.2, dead=10.0, after=30.0, ceiling=4.0),  # wrong: P@1 < .5
        _pair("shares no street", "match", 0.0, 0.0, dead=5.0, after=9.0, ceiling=None),  # wrong: strangers
        _pair("shares no street", "no match", None, 0.0, dead=5.0, after=None, ceiling=None),
        _pair("partial", "no match", None, 0.0, dead=5.0, after=None, ceiling=2.0),
    ]
    s = ws.summarize(results, "m")
    assert s["pairs"] == 6 and s["pairs_sharing_a_street"] == 3 and s["pairs_partial"] == 1
    assert s["mean_f_at_1_shared"] == pytest.approx((0.8 + 0.0 + 0.2) / 3)
    assert s["wrong_matches"] == 2 and s["missed_matches"] == 1
    assert s["wrong_matches_ceiling_p_below_half"] == 0  # no ceiling P@1 given
    assert s["no_street_said_no_match"] == 1 and s["pairs_sharing_no_street"] == 2
    assert s["seed_recall_shared"] == pytest.approx(2 / 3)
    # shape over the matched pairs with a ceiling: the first and the third, two maps each
    assert s["maps_judged_for_shape"] == 4
    assert s["mean_ate_dead_reckoning_m"] == pytest.approx(10.0)
    assert s["mean_ate_after_m"] == pytest.approx(19.0) and s["mean_ate_ceiling_m"] == pytest.approx(4.0)
    assert s["after_over_ceiling"] == pytest.approx(19.0 / 4.0)
    assert s["maps_worse_than_dead_reckoning_by_1m"] == 2
    assert s["maps_worse_than_dead_reckoning_and_ceiling_by_1m"] == 2  # the third: 30 m against 10 and 4
    assert s["median_seconds"] == pytest.approx(2.0)
    results[0]["pair"] = {"group": "kitti05"}
    fams = ws.summaries_by_family(results, ["m"])
    assert list(fams) == ["world", "kitti"] and fams["kitti"]["m"]["pairs"] == 1
    assert fams["world"]["m"]["pairs_sharing_a_street"] == 2


def test_f_at_1_against_the_ceiling_by_hand() -> None:
    # Three pairs share a street: F@1 .8 (ceiling .9), a "no match" (counts 0; ceiling .6) and
    # one whose ceiling was not computed (F@1 .5, left out of both means). Mean ceiling .75, mean
    # F@1 over the same two pairs .4: ratio .4 / .75. A pair sharing no street never counts.
    results = [
        _pair("shares a street", "match", 0.9, 0.8, dead=10.0, after=8.0, ceiling=4.0, f_ceiling=0.9),
        _pair("shares a street", "no match", None, 0.0, dead=10.0, after=None, ceiling=4.0, f_ceiling=0.6),
        _pair("shares a street", "match", 0.9, 0.5, dead=10.0, after=8.0, ceiling=None),
        _pair("shares no street", "no match", None, 0.0, dead=5.0, after=None, ceiling=None, f_ceiling=0.0),
    ]
    s = ws.summarize(results, "m")
    assert s["mean_f_at_1_shared"] == pytest.approx((0.8 + 0.0 + 0.5) / 3)
    assert s["mean_f_at_1_ceiling_shared"] == pytest.approx(0.75)
    assert s["f_at_1_over_ceiling"] == pytest.approx(0.4 / 0.75)
    # pair results written before the F@1 ceiling existed: no ceiling, no ratio
    for r in results:
        del r["f_at_1_ceiling"]
    s = ws.summarize(results, "m")
    assert s["mean_f_at_1_ceiling_shared"] is None and s["f_at_1_over_ceiling"] is None


def test_wrong_matches_whose_ceiling_is_below_half_by_hand() -> None:
    # Three wrong matches: two on shared streets, P@1 .3 and .4, whose shape ceilings' maps have
    # P@1 .45 (below .5: correct loops are "wrong" there too) and .9; one between sessions sharing
    # no street (never counted, whatever its ceiling). A right match with a ceiling at .2 does not
    # count either.
    results = [
        _pair("shares a street", "match", 0.3, 0.2, dead=10.0, after=9.0, ceiling=8.0, p_ceiling=0.45),
        _pair("shares a street", "match", 0.4, 0.3, dead=10.0, after=9.0, ceiling=8.0, p_ceiling=0.9),
        _pair("shares no street", "match", 0.0, 0.0, dead=5.0, after=9.0, ceiling=None, p_ceiling=0.1),
        _pair("shares a street", "match", 0.8, 0.7, dead=10.0, after=9.0, ceiling=8.0, p_ceiling=0.2),
    ]
    s = ws.summarize(results, "m")
    assert s["wrong_matches"] == 3 and s["wrong_matches_ceiling_p_below_half"] == 1


def test_maps_worse_than_both_their_dead_reckoning_and_their_ceiling_by_hand() -> None:
    # Hand-checked, two maps a pair: after 12 m against dead reckoning 10 m is worse by 2 m, but
    # its ceiling is 15 m (worse than both: no); after 17 m against 10 m and a 15 m ceiling is
    # worse than both by 2 m (yes); after 16 m is worse than both by exactly 1 m (not counted).
    results = [_pair("shares a street", "match", 0.9, 0.8, dead=10.0, after=12.0, ceiling=15.0),
               _pair("shares a street", "match", 0.9, 0.8, dead=10.0, after=17.0, ceiling=15.0),
               _pair("shares a street", "match", 0.9, 0.8, dead=10.0, after=16.0, ceiling=15.0)]
    s = ws.summarize(results, "m")
    assert s["maps_worse_than_dead_reckoning_by_1m"] == 6
    assert s["maps_worse_than_dead_reckoning_and_ceiling_by_1m"] == 2


@pytest.mark.slow
def test_build_run_and_resume_on_a_small_world(tmp_path) -> None:
    from deformap.testing.sessions import merge_test_config, small_world

    world = small_world(sessions=3, seed=0).sessions
    # naive runs on the configured front-end: exact, since the paper's PCA needs 128-d descriptors.
    config = merge_test_config().replace(retrieval="exact")
    params = ws.SessionBenchParams(real_geometry=False)
    manifest = ws.build_sessions_benchmark(tmp_path, config, params, seed=5, world=world)
    assert manifest["seed"] == 5 and len(manifest["pairs"]) == 6 and ws.is_sessions_benchmark(tmp_path)
    done = ws.run_sessions_benchmark(tmp_path, jobs=1, methods=["naive"])
    assert len(done["computed"]) == 6
    first = json.loads(ws.pair_file(tmp_path, manifest["pairs"][0]["id"]).read_text())
    assert first["seed"] == 5 and set(first["methods"]) == {"naive"} and "ate_ceiling_m" in first
    entry = first["methods"]["naive"]
    assert entry["verdict"] in ("match", "no match") and 0 <= entry["true_seeds"] <= entry["seeds"]
    # the verdict's confidence and its one-line reason, as `deformap match` writes them
    assert 0.0 <= entry["confidence"] <= 1.0 and entry["reason"].startswith(entry["verdict"] + ":")
    # resume adds a method and keeps the pair's dead reckoning and ceiling
    again = ws.run_sessions_benchmark(tmp_path, jobs=1, resume=True, methods=["naive", "single"])
    assert len(again["computed"]) == 6 and not again["kept"]
    after = json.loads(ws.pair_file(tmp_path, manifest["pairs"][0]["id"]).read_text())
    assert set(after["methods"]) == {"naive", "single"} and after["methods"]["naive"] == entry
    assert after["ate_ceiling_m"] == first["ate_ceiling_m"]
    assert "f_at_1_ceiling" in first and after["f_at_1_ceiling"] == first["f_at_1_ceiling"]
    assert after["p_at_1_ceiling"] == first["p_at_1_ceiling"]
    assert ws.run_sessions_benchmark(tmp_path, jobs=1, resume=True, methods=["naive"])["kept"] == \
        [p["id"] for p in manifest["pairs"]]
    payload = ws.write_sessions_report(tmp_path)
    assert set(payload["methods"]) == {"naive", "single"} and payload["pairs"] == 6
    assert "| naive |" in (tmp_path / "report.md").read_text()


def test_sessions_option_belongs_to_the_sessions_build(tmp_path, capsys) -> None:
    from deformap.cli.app import main

    for argv in (["bench", "--build", str(tmp_path / "b"), "--data", "synthetic", "--sessions", "5"],
                 ["bench", "--run", str(tmp_path / "b"), "--sessions", "5"],
                 ["bench", "--build", str(tmp_path / "c"), "--data", "sessions", "--sessions", "3"]):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2, argv
    assert "--sessions" in capsys.readouterr().err
