"""Whole-session matching on synthetic worlds: every ordered pair of sessions, the default pipeline.

    PYTHONPATH=src python benchmarks/whole_sessions.py --seed 1 --sessions 6 --jobs 2 \
        --json out/whole/s1.json [--pairs 01:03,03:01] [--only 01,03,08,11,s04]

It builds the world of ``deformap world --seed S --sessions N`` (the four built-in sessions 01,
03, 08, 11 plus extra sessions s04, ..., some of which share no street with others), and for every
ordered pair (query, reference) runs :func:`deformap.matching.match` (method ``robust``, its
``sequence`` front-end, the default config) and reports per pair:

- ground truth street sharing (SPEC section 11, :func:`deformap.session_evaluation.street_sharing`):
  metres of the query's travel within D (``match_radius_m``) of a reference pose facing the same
  way within 45 degrees in ground truth; ``shares`` when at least 100 m, ``none`` when no pose,
  ``some`` in between;
- the verdict, its confidence and reason (``MatchOutcome.verdict``);
- F@1 of the rank-1 hypothesis (:func:`deformap.assessment.ranked_qualities`), P@1;
- seed recall: whether a seed the method tried is true (its two poses within D in ground truth);
- the ATE (m) of each map aligned alone onto its ground truth
  (:func:`deformap.trajectory_error.single_map_error`): dead reckoning and rank 1;
- wall and CPU seconds of the match.

Summary: mean F@1 over pairs sharing a street (a "no match" counts 0), wrong matches (a "match"
whose rank 1 has P@1 < 0.5, or any "match" between sessions sharing no street) and missed matches
(a "no match" on a pair sharing a street), both by :func:`deformap.session_evaluation.judge_verdict`,
and the ATE after against dead reckoning on matched pairs. This is a research harness of the matcher, not the project's ``bench --data sessions``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

# The harness's labels for session_evaluation's street kinds (its JSON files use them).
SHARING_LABELS = {"shares a street": "shares", "partial": "some", "shares no street": "none"}


def _world(seed: int, sessions: int, folder: Path) -> list[str]:
    from deformap.synthetic.routes import ExtraRouteParams
    from deformap.synthetic.world import WorldConfig, build_world, write_world

    if not (folder / "world.json").exists():
        base = WorldConfig()
        world = build_world(base.replace(extra_routes=ExtraRouteParams(count=sessions - len(base.routes.names))), seed)
        write_world(world, folder)
    return [s["name"] for s in json.loads((folder / "world.json").read_text())["sessions"]]


def run_pair(folder: str, q_name: str, r_name: str, config_dict: dict | None = None) -> dict:
    """Match one ordered pair with the default pipeline and judge it against ground truth."""
    from deformap.assessment import ranked_qualities
    from deformap.config import Config
    from deformap.io.map import read_map
    from deformap.matching import match
    from deformap.scoring import consistent
    from deformap.session_evaluation import judge_verdict, street_sharing
    from deformap.trajectory_error import single_map_error

    config = Config.from_dict(config_dict) if config_dict else Config()
    q = read_map(Path(folder) / f"{q_name}.npz")
    r = read_map(Path(folder) / f"{r_name}.npz")
    qgt, rgt = np.asarray(q.ground_truth), np.asarray(r.ground_truth)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    outcome = match(q, r, "robust", config)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    street = street_sharing(qgt, rgt, config.match_radius_m)
    ranked = outcome.ranked
    verdict = getattr(outcome, "verdict", None)
    qualities = ranked_qualities(q, r, ranked.hypotheses[:1], config) if len(ranked) else []
    f1 = qualities[0].f_measure if qualities else 0.0
    p1 = qualities[0].precision if qualities else 0.0
    seeds = np.asarray(getattr(ranked, "seeds", np.zeros((0, 2))), dtype=np.int64).reshape(-1, 2)
    if seeds.shape[0] == 0:
        seeds = np.asarray(outcome.retrieval.seeds, dtype=np.int64).reshape(-1, 2)[: config.retrieval.seeds]
    true_seeds = int(consistent(qgt, rgt, seeds, config.match_radius_m).sum()) if seeds.size else 0
    ate = {"query": {"dead_reckoning": single_map_error(q.poses, qgt)},
           "reference": {"dead_reckoning": single_map_error(r.poses, rgt)}}
    if len(ranked) and ranked[0].merged_query is not None:
        ate["query"]["after"] = single_map_error(ranked[0].merged_query, qgt)
        ate["reference"]["after"] = single_map_error(ranked[0].merged_reference, rgt)
    said = verdict.verdict if verdict is not None else ("match" if len(ranked) else "no match")
    judged = judge_verdict(said, street.kind, p1 if len(ranked) else None)
    return {
        "query": q_name, "reference": r_name, "shared_m": round(street.shared_m, 1),
        "sharing": SHARING_LABELS[street.kind], "wrong_match": judged.wrong_match,
        "missed_match": judged.missed_match,
        "verdict": said, "confidence": None if verdict is None else round(verdict.confidence, 4),
        "reason": None if verdict is None else verdict.reason,
        "evidence": None if verdict is None else verdict.evidence,
        "f1": round(f1, 4), "p1": round(p1, 4), "loops": int(len(ranked[0].constraints)) if len(ranked) else 0,
        "seeds": int(seeds.shape[0]), "true_seeds": true_seeds,
        "ate_m": {k: {kk: round(vv, 2) for kk, vv in v.items()} for k, v in ate.items()},
        "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
    }


def summarise(rows: list[dict]) -> dict:
    """Mean F@1 over sharing pairs ("no match" counts 0), wrong and missed matches, ATE on matches."""
    from deformap.session_evaluation import made_worse

    sharing = [p for p in rows if p["sharing"] == "shares"]
    f = [p["f1"] if p["verdict"] == "match" else 0.0 for p in sharing]
    wrong = [p for p in rows if p["wrong_match"]]
    missed = [p for p in rows if p["missed_match"]]
    none_said_match = [p for p in rows if p["sharing"] == "none" and p["verdict"] == "match"]
    worse = []
    for p in rows:
        if p["verdict"] != "match":
            continue
        for role in ("query", "reference"):
            a = p["ate_m"][role]
            if "after" in a and made_worse(a["after"], a["dead_reckoning"])[0]:
                worse.append(f"{p['query']}->{p['reference']} {role} {a['dead_reckoning']}->{a['after']}")
    matched = [p for p in rows if p["verdict"] == "match" and "after" in p["ate_m"]["query"]]
    recall = [p for p in rows if p["sharing"] == "shares"]
    walls = sorted(p["wall_s"] for p in rows if p["query"] in BUILT_IN and p["reference"] in BUILT_IN)
    return {
        "pairs": len(rows), "pairs_sharing": len(sharing),
        "mean_f1_sharing": round(float(np.mean(f)), 4) if f else None,
        "wrong_matches": len(wrong), "wrong": [f"{p['query']}->{p['reference']}" for p in wrong],
        "missed_matches": len(missed), "missed": [f"{p['query']}->{p['reference']}" for p in missed],
        "no_street_said_match": len(none_said_match),
        "ate_worse_by_1m": worse,
        "mean_ate_query_dead_reckoning": round(float(np.mean([p["ate_m"]["query"]["dead_reckoning"] for p in matched])), 2) if matched else None,
        "mean_ate_query_after": round(float(np.mean([p["ate_m"]["query"]["after"] for p in matched])), 2) if matched else None,
        "mean_ate_reference_dead_reckoning": round(float(np.mean([p["ate_m"]["reference"]["dead_reckoning"] for p in matched])), 2) if matched else None,
        "mean_ate_reference_after": round(float(np.mean([p["ate_m"]["reference"]["after"] for p in matched])), 2) if matched else None,
        "seed_recall_sharing": f"{sum(p['true_seeds'] > 0 for p in recall)}/{len(recall)}",
        "median_wall_s_built_in": float(np.median(walls)) if walls else None,
        "median_cpu_s_built_in": float(np.median(sorted(p["cpu_s"] for p in rows if p["query"] in BUILT_IN
                                                        and p["reference"] in BUILT_IN))) if walls else None,
    }


BUILT_IN = ("01", "03", "08", "11")


def _line(p: dict) -> str:
    a = p["ate_m"]
    aq, ar = a["query"], a["reference"]
    conf = "-" if p["confidence"] is None else f"{p['confidence']:.2f}"
    return (f"{p['query']:>4}->{p['reference']:<4} {p['sharing']:>6} {p['shared_m']:7.0f} | {p['verdict']:>8} {conf:>5} "
            f"| F1 {p['f1']:.3f} P1 {p['p1']:.3f} loops {p['loops']:4d} | seeds {p['true_seeds']:3d}/{p['seeds']:<3d} "
            f"| ATE q {aq['dead_reckoning']:6.1f}->{aq.get('after', float('nan')):6.1f} "
            f"r {ar['dead_reckoning']:6.1f}->{ar.get('after', float('nan')):6.1f} | {p['wall_s']:5.1f} s "
            f"({p['cpu_s']:.1f} cpu) | {p['reason'] or ''}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sessions", type=int, default=6, help="sessions of the world (>= 4)")
    ap.add_argument("--only", default=None, help="comma-separated session names to pair (default: all)")
    ap.add_argument("--pairs", default=None, help="comma-separated q:r pairs (default: every ordered pair)")
    ap.add_argument("--world", type=Path, default=None, help="world folder (default: out/whole/world_s<seed>_n<N>)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--config", type=Path, default=None, help="config JSON (default: Config())")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    folder = args.world or Path("out/whole") / f"world_s{args.seed}_n{args.sessions}"
    folder.mkdir(parents=True, exist_ok=True)
    names = _world(args.seed, args.sessions, folder)
    if args.only:
        names = [n for n in names if n in args.only.split(",")]
    if args.pairs:
        pairs = [tuple(p.split(":")) for p in args.pairs.split(",")]
    else:
        pairs = [(a, b) for a in names for b in names if a != b]
    config_dict = json.loads(args.config.read_text()) if args.config else None
    rows: list[dict] = []
    started = time.perf_counter()

    def write(done: bool) -> None:
        # After every pair, so that a run stopped early keeps what it measured.
        if not args.json:
            return
        from deformap.config import Config

        from deformap.atomic import write_json

        args.json.parent.mkdir(parents=True, exist_ok=True)
        cfg = Config.from_dict(config_dict) if config_dict else Config()
        write_json(args.json, {"seed": args.seed, "sessions": args.sessions, "world": str(folder.name),
                               "config": cfg.to_dict(), "pairs": rows, "summary": summarise(rows),
                               "complete": done, "seconds": round(time.perf_counter() - started, 1),
                               "cpus": os.cpu_count()})

    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        futures = [pool.submit(run_pair, str(folder), a, b, config_dict) for a, b in pairs]
        for fut in futures:
            row = fut.result()
            rows.append(row)
            print(_line(row), flush=True)
            write(False)
    print(json.dumps(summarise(rows), indent=1))
    write(True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
