"""How often the shape ceiling itself is worse than dead reckoning, over odometry noise draws.

    PYTHONPATH=src python benchmarks/ceiling_noise.py --seed 0 --trials 20 --json out/ceiling_noise.json
    PYTHONPATH=src python benchmarks/ceiling_noise.py --seed 0 --sessions 8 --kinds merge --trials 10

Issue 23 asks that no matched map be worse (ATE aligned alone) than its own dead reckoning by
more than 1 m, and issue 24 the same of every merged session. On the seed-0 whole-session
benchmark the *shape ceiling* (the same solver given ground-truth loops) misses that on 21 of
102 maps. This script asks whether that is the world's one draw of odometry noise or the
estimator: it keeps the world's ground-truth routes (``--seed``), draws the odometry of every
session again ``--trials`` times (the four built-in ones; ``--sessions N`` adds the world's extra
sessions, as ``deformap world --sessions N`` does) from the world's own noise model
(:class:`deformap.odometry.OdometryNoise`, seeded by ``--noise-seed``), and for each draw (and
for the world's own draw) computes, with ground truth only (no matching):

- ``pair``: every ordered pair of sessions that share a street, the whole-session benchmark's shape
  ceiling (:func:`deformap.session_evaluation.map_shape_errors`: the merged pose graph with a loop
  from every query pose that sees the reference to its nearest reference pose facing the same
  way, the default config's loop model), each map aligned alone;
- ``merge``: the merge's ceiling over all sessions at once
  (:func:`deformap.multisession.ate.ceiling_solution`: the joint solver with every ground-truth
  same-direction loop between sessions and within each, under the merge's loop model).

Against each map's dead reckoning, also aligned alone. It prints, per draw kind, how many maps
the ceiling leaves worse than dead reckoning by more than 1 m, and the mean ATEs; and the same
for the third of maps whose dead reckoning was luckiest. JSON: every row and the summary.
Descriptors play no part (the world is built with 8-dimensional ones to save time; the routes
and odometry do not depend on them).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np


def redraw(maps: dict, rng: np.random.Generator, noise) -> dict:
    """Each map with odometry drawn again along its ground truth (same noise model), poses integrated from the origin."""
    from deformap.maps import Map
    from deformap.odometry import simulate_odometry

    out = {}
    for name, m in maps.items():
        odometry, cov = simulate_odometry(m.ground_truth, noise, rng)
        fresh = Map.from_odometry(name, odometry, cov, m.descriptors, ground_truth=m.ground_truth,
                                  timestamps=m.timestamps, metadata=m.metadata)
        out[name] = fresh
    return out


def one_draw(maps: dict, draw: int, config, merge_config, kinds: tuple[str, ...] = ("pair", "merge")) -> list[dict]:
    """Rows (kind, query, reference, map, dead_reckoning, ceiling) of one draw of odometry."""
    from deformap.multisession.align import ate_m
    from deformap.multisession.ate import ceiling_solution
    from deformap.session_evaluation import map_shape_errors, street_sharing

    rows = []
    names = list(maps)
    for q, r in itertools.permutations(names, 2) if "pair" in kinds else ():
        qm, rm = maps[q], maps[r]
        if street_sharing(qm.ground_truth, rm.ground_truth, config.match_radius_m).shared_m < 100.0:
            continue
        shape = map_shape_errors(qm, rm, config)
        if shape.ceiling is None:
            continue
        for side, name in (("query", q), ("reference", r)):
            rows.append({"draw": draw, "kind": "pair", "query": q, "reference": r, "map": name,
                         "dead_reckoning": round(shape.dead_reckoning[side], 3),
                         "ceiling": round(shape.ceiling[side], 3)})
    if "merge" not in kinds:
        return rows
    solution = ceiling_solution([maps[n] for n in names], [names], merge_config)
    for name in names:
        rows.append({"draw": draw, "kind": "merge", "query": None, "reference": None, "map": name,
                     "dead_reckoning": round(ate_m(maps[name].poses, maps[name].ground_truth), 3),
                     "ceiling": round(ate_m(solution.poses[name], maps[name].ground_truth), 3)})
    return rows


def summarise(rows: list[dict]) -> dict:
    """Counts of maps the ceiling leaves worse by more than WORSE_BY_M, overall and for the luckiest third."""
    from deformap.session_evaluation import WORSE_BY_M

    if not rows:
        return {"maps": 0}
    dr = np.array([r["dead_reckoning"] for r in rows])
    ceiling = np.array([r["ceiling"] for r in rows])
    worse = ceiling > dr + WORSE_BY_M
    lucky = dr <= np.quantile(dr, 1.0 / 3.0)
    return {"maps": int(dr.size), "worse_by_1m": int(worse.sum()), "share_worse": round(float(worse.mean()), 3),
            "mean_dead_reckoning_m": round(float(dr.mean()), 2), "mean_ceiling_m": round(float(ceiling.mean()), 2),
            "lucky_third_maps": int(lucky.sum()), "lucky_third_worse_by_1m": int((worse & lucky).sum()),
            "rest_worse_by_1m": int((worse & ~lucky).sum())}


def main(argv: list[str] | None = None) -> int:
    from deformap.session_evaluation import WORSE_BY_M

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="the world's seed (its routes and its own odometry draw)")
    parser.add_argument("--trials", type=int, default=20, help="further draws of every session's odometry")
    parser.add_argument("--sessions", type=int, default=4, help="sessions of the world (4 built-in, then extra ones)")
    parser.add_argument("--kinds", nargs="+", choices=("pair", "merge"), default=["pair", "merge"])
    parser.add_argument("--noise-seed", type=int, default=12345, help="seed of the further draws")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    from deformap.atomic import write_json
    from deformap.config import Config
    from deformap.multisession.run import default_config, merge_config
    from deformap.synthetic.routes import ExtraRouteParams
    from deformap.synthetic.world import WorldConfig, build_world

    base = WorldConfig()
    extra = max(0, args.sessions - len(base.routes.names))
    world = build_world(base.replace(appearance=dataclasses.replace(base.appearance, descriptor_dim=8),
                                     extra_routes=ExtraRouteParams(count=extra)), args.seed)
    maps = dict(world.sessions)
    config, joint = Config(), merge_config(default_config())
    rng = np.random.default_rng(args.noise_seed)
    rows: list[dict] = []
    for draw in range(-1, args.trials):
        drawn = maps if draw < 0 else redraw(maps, rng, base.odometry)
        rows += one_draw(drawn, draw, config, joint, tuple(args.kinds))
        mine = [r for r in rows if r["draw"] == draw]
        worse = sum(r["ceiling"] > r["dead_reckoning"] + WORSE_BY_M for r in mine)
        print(f"draw {'world' if draw < 0 else draw}: {worse} of {len(mine)} ceiling maps worse than dead reckoning "
              f"by > {WORSE_BY_M:g} m", file=sys.stderr, flush=True)
    summary = {}
    print(f"seed {args.seed}, {len(maps)} sessions, {args.trials} further odometry draws (noise seed {args.noise_seed})")
    print("| ceiling | draws | maps | worse by > 1 m | share | mean dead reckoning (m) | mean ceiling (m) "
          "| worse among the luckiest third | worse among the rest |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind in ("pair", "merge"):
        for label, picked in (("the world's draw", [r for r in rows if r["kind"] == kind and r["draw"] < 0]),
                              ("further draws", [r for r in rows if r["kind"] == kind and r["draw"] >= 0])):
            s = summarise(picked)
            summary[f"{kind}/{'world' if label.startswith('the') else 'further'}"] = s
            if s["maps"]:
                print(f"| {kind} | {label} | {s['maps']} | {s['worse_by_1m']} | {s['share_worse']:.2f} | "
                      f"{s['mean_dead_reckoning_m']:.1f} | {s['mean_ceiling_m']:.1f} | "
                      f"{s['lucky_third_worse_by_1m']} of {s['lucky_third_maps']} | "
                      f"{s['rest_worse_by_1m']} of {s['maps'] - s['lucky_third_maps']} |")
    if args.json is not None:
        write_json(args.json, {"seed": args.seed, "sessions": len(maps), "trials": args.trials, "noise_seed": args.noise_seed,
                               "worse_by_m": WORSE_BY_M, "summary": summary, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
