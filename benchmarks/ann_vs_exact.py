"""``ann`` against ``exact``, side by side: the same queries searched by both front-ends in
alternation, in one process, so that both see the same machine load.

Cases: every ordered pair of whole sessions of the synthetic world (``--world DIR`` of session map
files, or ``build_world(--seed)``), and one generated 2,600 x 2,600 x 4,096-d retrieval (the one
of ``benchmarks/retrieval.py``'s scale section). Per case: both indexes are built ``--repeats``
times and searched ``--repeats`` times, alternating exact and ann; reported are medians of the
process CPU seconds (all threads) and of the wall seconds of fit and search, the median over the
repeats of exact's search CPU seconds over ann's (paired: the two searches of one repeat ran back
to back), and ann's recall of exact's pairs of C (its top-``per_query`` lists). numpy's hugepage
advice is off, as in the command line (``deformap.hugepages``; ``--hugepage-advice numpy`` keeps
numpy's default, under which exact's search time jumps by up to 3x between identical calls).

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/ann_vs_exact.py [--world DIR | --seed 0] [--repeats 5]
        [--threads 1] [--pairs all|first] [--no-generated] [--out FILE] [--set FIELD=VALUE ...]
        [--hugepage-advice off|numpy]

``--set`` overrides a config field of ``ann`` (e.g. ``--set ann_candidates=25``).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported; --threads raises the limit below

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from deformap.config import Config  # noqa: E402
from deformap.hugepages import disable_hugepage_advice  # noqa: E402
from deformap.retrieval import build_index  # noqa: E402

from retrieval import generated, load_sessions, recall_of_exact, threads  # noqa: E402


def _timed(fn: Any) -> tuple[Any, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.process_time() - cpu, time.perf_counter() - wall


def side_by_side(query: np.ndarray, reference: np.ndarray, ann_config: Config, repeats: int) -> dict[str, Any]:
    """Fit and search of both front-ends, alternating, ``repeats`` times; medians and the paired ratio."""
    exact_config = ann_config.replace(retrieval="exact")
    runs: dict[str, list[tuple[float, float, float, float]]] = {"exact": [], "ann": []}
    results = {}
    for _ in range(repeats):
        for name, config in (("exact", exact_config), ("ann", ann_config)):
            index, fit_cpu, fit_wall = _timed(lambda: build_index(reference, config))
            result, search_cpu, search_wall = _timed(lambda: index.search(query))
            runs[name].append((fit_cpu, fit_wall, search_cpu, search_wall))
            results[name] = result
            del index
    out: dict[str, Any] = {}
    for name, rows in runs.items():
        a = np.array(rows)
        out[name] = {"fit_cpu": float(np.median(a[:, 0])), "fit_wall": float(np.median(a[:, 1])),
                     "search_cpu": float(np.median(a[:, 2])), "search_wall": float(np.median(a[:, 3])),
                     "search_cpu_min": float(a[:, 2].min()),
                     "total_cpu": float(np.median(a[:, 0] + a[:, 2])), "total_wall": float(np.median(a[:, 1] + a[:, 3]))}
    e, n = np.array(runs["exact"]), np.array(runs["ann"])
    out["search_cpu_ratio"] = float(np.median(e[:, 2] / n[:, 2]))  # paired: one repeat's two searches
    out["search_wall_ratio"] = float(np.median(e[:, 3] / n[:, 3]))
    out["recall_of_exact"] = recall_of_exact(results["ann"], results["exact"], reference.shape[0])
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", type=Path, default=None, help="folder of session map files (default: build_world(--seed))")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="BLAS and faiss threads (default 1)")
    parser.add_argument("--pairs", choices=("all", "first"), default="all",
                        help="every ordered session pair, or only the first (01 against 03)")
    parser.add_argument("--no-generated", action="store_true")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="an ann config override")
    parser.add_argument("--out", type=Path, default=None, help="also write the numbers as JSON")
    parser.add_argument("--hugepage-advice", choices=("off", "numpy"), default="off",
                        help="off (as the command line runs, deformap.hugepages) or numpy's default")
    args = parser.parse_args(argv)
    if args.hugepage_advice == "off":
        disable_hugepage_advice()
    overrides = {k: json.loads(v) for k, v in (item.split("=", 1) for item in args.set)}
    ann_config = Config().replace(retrieval="ann").replace(**overrides)
    cases: dict[str, Any] = {}
    print(f"ann ({ann_config.retrieval.ann.index}, pca_dim {ann_config.retrieval.pca_dim}, {ann_config.retrieval.ann.candidates} candidates) against "
          f"exact, {args.threads} thread(s), medians of {args.repeats} alternating repeats; CPU seconds, wall in brackets")
    with threads(args.threads):
        sessions = load_sessions(args.world, args.seed)
        pairs = list(itertools.permutations(sessions, 2))
        for qname, rname in pairs[:1] if args.pairs == "first" else pairs:
            cases[f"{qname}->{rname}"] = side_by_side(sessions[qname].descriptors, sessions[rname].descriptors,
                                                      ann_config, args.repeats)
            _print(f"{qname}->{rname}", cases[f"{qname}->{rname}"])
        if not args.no_generated:
            query, reference, _ = generated(2_600, 2_600, 4_096)
            cases["generated"] = side_by_side(query, reference, ann_config, args.repeats)
            _print("generated", cases["generated"])
    sess = [v for k, v in cases.items() if k != "generated"]
    if len(sess) > 1:
        print(f"whole sessions, mean of {len(sess)} pairs: search ratio (CPU) {np.mean([c['search_cpu_ratio'] for c in sess]):.1f}x "
              f"(min {min(c['search_cpu_ratio'] for c in sess):.1f}x), recall {np.mean([c['recall_of_exact'] for c in sess]):.3f} "
              f"(min {min(c['recall_of_exact'] for c in sess):.3f}), fit + search CPU: exact "
              f"{np.mean([c['exact']['total_cpu'] for c in sess]):.3f} s, ann {np.mean([c['ann']['total_cpu'] for c in sess]):.3f} s")
    if args.out is not None:
        args.out.write_text(json.dumps({"config": ann_config.to_dict(), "threads": args.threads,
                                        "repeats": args.repeats, "hugepage_advice": args.hugepage_advice,
                                        "cases": cases}, indent=1))


def _print(name: str, c: dict[str, Any]) -> None:
    e, a = c["exact"], c["ann"]
    print(f"{name:>10}: search exact {e['search_cpu']:.3f} ({e['search_wall']:.3f}) s, ann {a['search_cpu']:.4f} "
          f"({a['search_wall']:.4f}) s: {c['search_cpu_ratio']:.1f}x CPU ({c['search_wall_ratio']:.1f}x wall); "
          f"fit exact {e['fit_cpu']:.3f}, ann {a['fit_cpu']:.3f} s; fit + search exact {e['total_cpu']:.3f}, "
          f"ann {a['total_cpu']:.3f} s; recall of exact {c['recall_of_exact']:.3f}", flush=True)


if __name__ == "__main__":
    main()
