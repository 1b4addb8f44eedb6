"""Retrieval benchmark: hash table vs brute force on every ordered session pair of a world.

For each ordered pair (query session, reference session) it measures, for the hash path and the
brute-force path (exact L2 k-NN): time per query image, candidates compared per query image,
the recall of the brute-force top-``per_query`` lists found by the hash path, and the fraction of
seeds (and of all correspondences) within ``match_radius_m`` in ground truth. It also reports the
index memory per reference image, and times the probe step of our hash table against faiss's
``IndexBinaryHash`` (nflip probing, one thread; the bucket cap applied afterwards, since faiss
has none), on the world and on a stress case of clustered codes where the cap bites.

It also times one 2,600 x 2,600 retrieval of 4,096-d descriptors, and (when the shared data is
beside the repository) runs Nordland winter queries against the summer reference (real images,
patch-normalised pixels as descriptors).

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/retrieval.py [--seed 0] [--world DIR] [--out FILE]
        [--no-scale] [--no-nordland] [--no-faiss]

Without ``--world`` the synthetic world is built in memory with ``build_world(seed=SEED)``; with
it, every ``*.npz`` map file in DIR (e.g. written by ``deformap world --out DIR``) is a session.
"""

from __future__ import annotations

import os

# Single-threaded BLAS unless the caller says otherwise: on a shared machine, multithreaded
# OpenBLAS stalls when its threads are descheduled (the PCA's eigensolver took 3-18 s instead of
# under 1 s on our 2 shared cores), and one thread for both paths keeps the comparison fair.
# Must be set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from deformap.atomic import write_json  # noqa: E402
from deformap.config import Config  # noqa: E402
from deformap.maps import Map  # noqa: E402
from deformap.retrieval import brute_force_search, build_index, ground_truth_precision  # noqa: E402
from deformap.retrieval.hashtable import HashTable  # noqa: E402
from deformap.experiment.sources import data_root

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "retrieval.json"


def _pair_set(pairs: np.ndarray) -> set[tuple[int, int]]:
    return set(map(tuple, pairs.tolist()))


def _faiss_probe(table: HashTable, reference_codes: np.ndarray, query_codes: np.ndarray, radius: int,
                 cap: int) -> tuple[float, set[tuple[int, int]], int] | None:
    """Candidates from faiss IndexBinaryHash (range search within ``radius``, cap applied after)."""
    try:
        import faiss
    except ImportError:
        return None
    bits = table.bits
    nbytes = (bits + 7) // 8

    def pack(codes: np.ndarray) -> np.ndarray:  # bit j of the key -> bit j of the byte string
        return np.ascontiguousarray(codes.astype("<i8").view(np.uint8).reshape(-1, 8)[:, :nbytes])

    faiss.omp_set_num_threads(1)  # our probe is single-threaded numpy: compare like with like
    index = faiss.IndexBinaryHash(8 * nbytes, bits)
    index.nflip = radius
    index.add(pack(reference_codes))
    size_of = np.empty(reference_codes.size, dtype=np.int64)
    size_of[table.members] = np.repeat(table.sizes, table.sizes)
    start = time.perf_counter()
    lims, _, ids = index.range_search(pack(query_codes), radius + 1)  # faiss keeps distance < radius
    query = np.repeat(np.arange(query_codes.size), np.diff(lims).astype(np.int64))
    keep = size_of[ids] <= cap
    seconds = time.perf_counter() - start
    return seconds, set(zip(query[keep].tolist(), ids[keep].tolist())), int(ids.size)


def _probe_comparison(index: Any, query_codes: np.ndarray, config: Config, repeats: int = 7) -> dict[str, Any]:
    """Best-of-``repeats`` seconds of the probe step, ours vs faiss (the machine is shared: the
    minimum is the least disturbed run)."""
    table = index.table
    ours_s = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        ours = table.probe(query_codes, config.hamming_radius, config.bucket_cap)
        ours_s = min(ours_s, time.perf_counter() - start)
    best = None
    for _ in range(repeats):
        got = _faiss_probe(table, index.codes, query_codes, config.hamming_radius, config.bucket_cap)
        if got is None:
            return {"ours_s": ours_s, "faiss_s": None, "same_candidates": None}
        best = got if best is None or got[0] < best[0] else best
    if best is None:  # repeats < 1
        raise ValueError("repeats must be at least 1")
    same = best[1] == set(zip(ours.query.tolist(), ours.reference.tolist()))
    return {"ours_s": ours_s, "faiss_s": best[0], "same_candidates": same, "candidates": int(ours.query.size),
            "faiss_enumerated": best[2]}


def _stress_codes(seed: int = 0, references: int = 26_000, queries: int = 2_600) -> tuple[np.ndarray, np.ndarray]:
    """Codes piled into 60 clusters (so many buckets exceed the cap): where the cap matters."""
    rng = np.random.default_rng(seed)
    centres = rng.integers(0, 2**20, 60)
    ref = centres[rng.integers(0, 60, references)] ^ ((1 << rng.integers(0, 20, references)) * (rng.random(references) < 0.3))
    qry = ref[rng.integers(0, references, queries)] ^ (1 << rng.integers(0, 20, queries))
    return ref.astype(np.int64), qry.astype(np.int64)


def scale_check(config: Config, images: int = 2_600, dim: int = 4_096, seed: int = 0) -> dict[str, Any]:
    """Wall time of one ``images`` x ``images`` retrieval of ``dim``-d descriptors, both paths.

    Descriptors: 64 latent factors of decreasing strength plus isotropic noise; the query is a
    noisy, shuffled copy of the reference (so every query has a true counterpart).
    """
    rng = np.random.default_rng(seed)
    latent = rng.standard_normal((images, 64)).astype(np.float32) * np.linspace(3, 0.5, 64).astype(np.float32)
    mixing = rng.standard_normal((64, dim)).astype(np.float32) / 8
    reference = latent @ mixing + 0.3 * rng.standard_normal((images, dim)).astype(np.float32)
    truth = rng.permutation(images)
    query = reference[truth] + 0.3 * rng.standard_normal((images, dim)).astype(np.float32)
    start = time.perf_counter()
    index = build_index(reference, config)
    build_s = time.perf_counter() - start
    hashed = index.search(query)
    hash_s = time.perf_counter() - start
    start = time.perf_counter()
    exact = brute_force_search(query, reference, config)
    brute_s = time.perf_counter() - start
    def top1(result: Any) -> float:  # the planted counterpart is each query's best pair in C
        best = {}
        for (q, r) in result.pairs.tolist():  # C is sorted by L2: the first pair of a query is its best
            best.setdefault(q, r)
        return sum(truth[q] == r for q, r in best.items()) / images
    return {"images": images, "dim": dim, "hash_build_s": build_s, "hash_total_s": hash_s,
            "brute_force_s": brute_s, "hash_candidates_per_query": hashed.candidates_compared / images,
            "hash_top1_recall": top1(hashed), "brute_force_top1_recall": top1(exact)}


NORDLAND_DIR = (data_root() or Path("no-shared-data")) / "nordland_64x32_summer_winter"


def nordland_check(config: Config, tolerance: int = 1) -> dict[str, Any] | None:
    """Real appearance: Nordland winter queries against the summer reference, with the project's
    weight-free patch-normalised descriptor (:mod:`deformap.features.patchnorm`) and the moving
    frames of :mod:`deformap.experiment.nordland`. Frames are aligned across seasons, so query k's
    true match is reference k; a pair is right within ``tolerance`` frames (1 frame = D = 10 m at
    the Nordland benchmark's 6 m spacing). Reports each path's top-1 hit rate (best pair of C
    right), seed precision, candidates per query and time. None when the shared data is absent."""
    if not (NORDLAND_DIR / "nordland_64x32_gray.npz").exists():
        return None
    from deformap.experiment.nordland import END_FRAME, FIRST_FRAME
    from deformap.features.patchnorm import patchnorm_descriptors
    from deformap.io.nordland import read_nordland
    from deformap.retrieval.codes import hamming

    data = read_nordland(NORDLAND_DIR)
    summer = patchnorm_descriptors(data.summer[FIRST_FRAME:END_FRAME])
    winter = patchnorm_descriptors(data.winter[FIRST_FRAME:END_FRAME])
    n = winter.shape[0]
    out: dict[str, Any] = {"queries": n, "references": int(summer.shape[0]), "dim": int(summer.shape[1]),
                           "tolerance_frames": tolerance}
    results = {}
    for path in ("hash", "brute_force"):
        start = time.perf_counter()
        if path == "hash":
            index = build_index(summer, config, "summer")
            result = index.search(winter, "winter")
        else:
            result = brute_force_search(winter, summer, config, "winter", "summer")
        seconds = time.perf_counter() - start
        results[path] = result
        first = np.unique(result.pairs[:, 0], return_index=True)[1]  # C is L2-sorted: first = best
        best = result.pairs[first]
        seeds_right = np.abs(result.seeds[:, 0] - result.seeds[:, 1]) <= tolerance
        out[path] = {
            "seconds": seconds,
            "candidates_per_query": result.candidates_compared / n,
            "queries_with_candidates": result.queries_with_candidates,
            "top1_hit_rate": float((np.abs(best[:, 0] - best[:, 1]) <= tolerance).sum() / n),
            "seed_precision": float(seeds_right.mean()) if seeds_right.size else 0.0,
        }
    found = _pair_set(results["hash"].pairs)
    exact = _pair_set(results["brute_force"].pairs)
    out["recall_of_brute_force_top"] = sum(p in found for p in exact) / max(len(exact), 1)
    # Why the hash path finds little here: how many bits the true pair's codes differ by.
    true_bits = hamming(index.projection.encode(winter), index.codes)
    out["true_pair_hamming_quartiles"] = [float(v) for v in np.percentile(true_bits, [25, 50, 75])]
    out["true_pair_within_radius"] = float((true_bits <= config.hamming_radius).mean())
    return out


def run_benchmark(sessions: dict[str, Map], config: Config, compare_faiss: bool = True) -> dict[str, Any]:
    """Measure hash vs brute-force retrieval on every ordered pair of ``sessions``."""
    indexes: dict[str, Any] = {}
    build_seconds: dict[str, float] = {}
    memory: dict[str, dict[str, float]] = {}
    for name, ref in sessions.items():
        start = time.perf_counter()
        indexes[name] = build_index(ref.descriptors, config, name)
        build_seconds[name] = time.perf_counter() - start
        index = indexes[name]
        memory[name] = {
            "index_bytes_per_reference": index.index_nbytes() / len(ref),
            "pca_bytes_per_reference": index.projection.pca.nbytes / len(ref),
            "descriptor_bytes_per_reference": ref.descriptors.nbytes / len(ref),
        }
    rows = []
    for qname, rname in itertools.permutations(sessions, 2):
        query, ref = sessions[qname], sessions[rname]
        start = time.perf_counter()
        hashed = indexes[rname].search(query.descriptors, qname)
        hash_s = time.perf_counter() - start
        start = time.perf_counter()
        exact = brute_force_search(query.descriptors, ref.descriptors, config, qname, rname)
        brute_s = time.perf_counter() - start
        found = _pair_set(hashed.pairs)
        recall = sum(p in found for p in _pair_set(exact.pairs)) / max(exact.pairs.shape[0], 1)
        q_gt, r_gt, radius = query.ground_truth, ref.ground_truth, config.match_radius_m
        row: dict[str, Any] = {
            "query": qname,
            "reference": rname,
            "queries": len(query),
            "references": len(ref),
            "hash": {
                "seconds_per_query": hash_s / len(query),
                "candidates_per_query": hashed.candidates_compared / len(query),
                "queries_with_candidates": hashed.queries_with_candidates,
                "correspondences": hashed.correspondences,
                "buckets_dropped": hashed.buckets_dropped,
                "seed_precision": ground_truth_precision(q_gt, r_gt, hashed.seeds, radius),
                "correspondence_precision": ground_truth_precision(q_gt, r_gt, hashed.pairs, radius),
            },
            "brute_force": {
                "seconds_per_query": brute_s / len(query),
                "candidates_per_query": exact.candidates_compared / len(query),
                "correspondences": exact.correspondences,
                "seed_precision": ground_truth_precision(q_gt, r_gt, exact.seeds, radius),
                "correspondence_precision": ground_truth_precision(q_gt, r_gt, exact.pairs, radius),
            },
            "recall_of_brute_force_top": recall,
        }
        if compare_faiss:
            codes = indexes[rname].projection.encode(query.descriptors)
            row["probe"] = _probe_comparison(indexes[rname], codes, config)
        rows.append(row)
    out: dict[str, Any] = {"pairs": rows, "index_build_seconds": build_seconds, "memory": memory,
                           "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    if compare_faiss:
        ref_codes, qry_codes = _stress_codes()
        table = HashTable.build(ref_codes, 20)
        stress_index = type("StressIndex", (), {"table": table, "codes": ref_codes})()
        stress_config = config.replace(code_bits=20)
        out["probe_stress"] = {"references": int(ref_codes.size), "queries": int(qry_codes.size),
                               "oversized_buckets": table.oversized(config.bucket_cap),
                               **_probe_comparison(stress_index, qry_codes, stress_config)}
    return out


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def summarise(result: dict[str, Any]) -> dict[str, Any]:
    """Means over all pairs of each measured quantity."""
    rows = result["pairs"]
    summary: dict[str, Any] = {}
    for path in ("hash", "brute_force"):
        summary[path] = {key: _mean([r[path][key] for r in rows])
                         for key in ("seconds_per_query", "candidates_per_query", "seed_precision",
                                     "correspondence_precision")}
    summary["recall_of_brute_force_top"] = _mean([r["recall_of_brute_force_top"] for r in rows])
    summary["index_bytes_per_reference"] = _mean([m["index_bytes_per_reference"] for m in result["memory"].values()])
    return summary


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_table(result: dict[str, Any]) -> None:
    head = (f"{'pair':>7} | {'hash ms/q':>9} {'cand/q':>7} {'seedP':>5} {'CP':>5} | "
            f"{'brute ms/q':>10} {'cand/q':>7} {'seedP':>5} {'CP':>5} | {'recall':>6} | {'probe ours/faiss ms':>19}")
    print(head)
    print("-" * len(head))
    for r in result["pairs"]:
        h, b = r["hash"], r["brute_force"]
        probe = r.get("probe") or {}
        probe_txt = (f"{1e3 * probe['ours_s']:.2f}/{_fmt(None if probe.get('faiss_s') is None else 1e3 * probe['faiss_s'], '.2f')}"
                     if probe else "-")
        print(f"{r['query'] + '>' + r['reference']:>7} | {1e3 * h['seconds_per_query']:9.3f} {h['candidates_per_query']:7.1f} "
              f"{_fmt(h['seed_precision'], '5.2f')} {_fmt(h['correspondence_precision'], '5.2f')} | "
              f"{1e3 * b['seconds_per_query']:10.3f} {b['candidates_per_query']:7.0f} {_fmt(b['seed_precision'], '5.2f')} "
              f"{_fmt(b['correspondence_precision'], '5.2f')} | {r['recall_of_brute_force_top']:6.3f} | {probe_txt:>19}")
    s = result["summary"]
    print("-" * len(head))
    print(f"mean: hash {1e3 * s['hash']['seconds_per_query']:.3f} ms/query, {s['hash']['candidates_per_query']:.1f} "
          f"candidates/query, seed precision {_fmt(s['hash']['seed_precision'], '.3f')}; brute force "
          f"{1e3 * s['brute_force']['seconds_per_query']:.3f} ms/query, seed precision "
          f"{_fmt(s['brute_force']['seed_precision'], '.3f')}; recall of the brute-force top-N "
          f"{s['recall_of_brute_force_top']:.3f}")
    builds = ", ".join(f"{k} {v:.2f} s" for k, v in result["index_build_seconds"].items())
    print(f"index build (PCA + codes + table): {builds}")
    print(f"index memory per reference image: {s['index_bytes_per_reference']:.1f} B (codes + table); "
          + ", ".join(f"{k}: PCA model {m['pca_bytes_per_reference']:.0f} B, descriptors "
                      f"{m['descriptor_bytes_per_reference']:.0f} B" for k, m in list(result["memory"].items())[:1]))
    stress = result.get("probe_stress")
    if stress:
        print(f"probe stress ({stress['references']} references in clusters, {stress['oversized_buckets']} buckets over "
              f"the cap, {stress['queries']} queries): ours {1e3 * stress['ours_s']:.2f} ms, faiss "
              f"{_fmt(None if stress['faiss_s'] is None else 1e3 * stress['faiss_s'], '.2f')} ms, same candidates "
              f"{stress['same_candidates']} ({stress.get('faiss_enumerated')} enumerated by faiss to keep "
              f"{stress.get('candidates')})")


def print_scale(scale: dict[str, Any]) -> None:
    print(f"scale: {scale['images']} x {scale['images']} images, {scale['dim']}-d: hash {scale['hash_total_s']:.2f} s "
          f"(build {scale['hash_build_s']:.2f} s, {scale['hash_candidates_per_query']:.1f} candidates/query, "
          f"top-1 recall {scale['hash_top1_recall']:.3f}); brute force {scale['brute_force_s']:.2f} s "
          f"(top-1 recall {scale['brute_force_top1_recall']:.3f})")


def print_nordland(nord: dict[str, Any]) -> None:
    h, b = nord["hash"], nord["brute_force"]
    print(f"nordland winter->summer ({nord['queries']} x {nord['references']}, {nord['dim']}-d, hit = within "
          f"{nord['tolerance_frames']} frames): hash top-1 {h['top1_hit_rate']:.3f}, seeds {h['seed_precision']:.2f}, "
          f"{h['candidates_per_query']:.1f} cand/q, {h['queries_with_candidates']} queries with candidates, "
          f"{h['seconds']:.2f} s; brute force top-1 {b['top1_hit_rate']:.3f}, seeds {b['seed_precision']:.2f}, "
          f"{b['seconds']:.2f} s; recall of the brute-force top-N {nord['recall_of_brute_force_top']:.3f}; "
          f"true pairs' code distance quartiles {nord['true_pair_hamming_quartiles']} bits, "
          f"{nord['true_pair_within_radius']:.3f} within the radius")


def load_sessions(world: Path | None, seed: int) -> dict[str, Map]:
    if world is not None:
        from deformap.io.map import read_map

        files = sorted(world.glob("*.npz"))
        if len(files) < 2:
            raise SystemExit(f"{world}: need at least two .npz map files, found {len(files)}")
        return {f.stem: read_map(f) for f in files}
    from deformap.synthetic.world import build_world

    return dict(build_world(seed=seed).sessions)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic world (default 0)")
    parser.add_argument("--world", type=Path, default=None, help="folder of session map files instead of building the world")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON output (default {DEFAULT_OUT.name} in benchmarks/results)")
    parser.add_argument("--no-scale", action="store_true", help="skip the 2,600 x 2,600 4,096-d timing")
    parser.add_argument("--no-nordland", action="store_true", help="skip the Nordland summer/winter real-data check")
    parser.add_argument("--no-faiss", action="store_true", help="skip the probe comparison with faiss IndexBinaryHash")
    args = parser.parse_args(argv)
    config = Config()
    start = time.perf_counter()
    sessions = load_sessions(args.world, args.seed)
    world_s = time.perf_counter() - start
    result = run_benchmark(sessions, config, compare_faiss=not args.no_faiss)
    if not args.no_scale:
        result["scale"] = scale_check(config)
    if not args.no_nordland:
        result["nordland"] = nordland_check(config)
    result["summary"] = summarise(result)
    result.update({"sessions": {k: len(v) for k, v in sessions.items()}, "world_seconds": world_s,
                   "total_seconds": time.perf_counter() - start, "config": config.to_dict(),
                   "seed": args.seed if args.world is None else None})
    print_table(result)
    if "scale" in result:
        print_scale(result["scale"])
    if result.get("nordland"):
        print_nordland(result["nordland"])
    write_json(args.out, result)
    print(f"wrote {args.out} (total {result['total_seconds']:.1f} s)")


if __name__ == "__main__":
    main()
