"""Retrieval benchmark: every front-end (``Config.retrieval``) on the same inputs, measured against
exact search.

Sections (each can be skipped):

* **sessions**: the synthetic world's whole sessions (``build_world(seed)``), every ordered pair
  of sessions; each reference session's index is built once and searched by the three others.
* **tasks**: the map-matching benchmark's tasks (``deformap bench --build``) of the synthetic
  campus, KITTI, NCLT GPS and Nordland (uncertain scenario: retrieval reads only the descriptors
  and ground truth, which both scenarios share); built into a temporary folder unless given
  with ``--bench DATA=DIR``.
* **nordland**: place recognition on Nordland (all moving winter frames against the summer
  frames, the project's patch-normalised descriptor): recall@1/5/10 with a hit within 1 frame,
  the convention of place-recognition papers.
* **scale**: one 2,600 x 2,600 retrieval of 4,096-d generated descriptors, every front-end side by
  side (``seconds_fit``, ``seconds_search``), with 1 BLAS thread and with 2; with ``--scale-100k``
  also a 100,000-image reference.

Per front-end it reports: recall of the exact top-``per_query`` lists (the fraction of exact's
pairs of C that the front-end's C contains), true pairs of C per task (pairs whose poses lie
within ``match_radius_m`` in ground truth), query poses covered (the fraction of query poses with
a reference pose within ``match_radius_m`` that get at least one true pair), seed precision, time
per query image, build time, memory per reference image, and for ``paper`` the PCA's share of its
whole retrieval.

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/retrieval.py [--seed 0] [--out FILE] [--front-ends a,b,...]
        [--data synthetic,kitti,nclt-gps,nordland] [--bench DATA=DIR ...] [--world DIR]
        [--no-sessions] [--no-tasks] [--no-nordland] [--no-scale] [--scale-100k]

Timings: one BLAS and faiss thread unless a section says otherwise (``OPENBLAS_NUM_THREADS``,
``OMP_NUM_THREADS`` are set to 1 unless already set, before numpy is imported); the scale section
also runs with 2 threads (threadpoolctl and faiss). Each timing is the best of ``--repeats`` runs
where stated: the development machine is shared.
"""

from __future__ import annotations

import os

# Single-threaded BLAS unless the caller says otherwise: on a shared machine, multithreaded
# OpenBLAS stalls when its threads are descheduled, and one thread for every front-end keeps the
# comparison fair. Must be set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, Iterator  # noqa: E402

import numpy as np  # noqa: E402

from deformap.atomic import write_json  # noqa: E402
from deformap.config import RETRIEVAL_FRONT_ENDS, Config  # noqa: E402
from deformap.experiment.sources import data_root  # noqa: E402
from deformap.maps import Map  # noqa: E402
from deformap.retrieval import RetrievalResult, build_index  # noqa: E402
from deformap.retrieval.pca import fit_pca  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "retrieval.json"
SHARED = data_root() or Path("no-shared-data")  # $DEFORMAP_DATA_DIR, else ../shared/data
TASK_DATA = ("synthetic", "kitti", "nclt-gps", "nordland")


def available_front_ends() -> tuple[str, ...]:
    """Every registered front-end that can run here (``ann`` needs faiss)."""
    have_faiss = importlib.util.find_spec("faiss") is not None
    return tuple(n for n in RETRIEVAL_FRONT_ENDS if n != "ann" or have_faiss)


@contextmanager
def threads(n: int) -> Iterator[None]:
    """BLAS and faiss limited to ``n`` threads inside the block."""
    from threadpoolctl import threadpool_limits

    faiss = None
    if importlib.util.find_spec("faiss") is not None:
        import faiss
        previous = faiss.omp_get_max_threads()
        faiss.omp_set_num_threads(n)
    try:
        with threadpool_limits(limits=n):
            yield
    finally:
        if faiss is not None:
            faiss.omp_set_num_threads(previous)


# --- per-result measures --------------------------------------------------------------------------

def pair_keys(pairs: np.ndarray, n_reference: int) -> np.ndarray:
    return np.unique(pairs[:, 0].astype(np.int64) * n_reference + pairs[:, 1])


def recall_of_exact(result: RetrievalResult, exact: RetrievalResult, n_reference: int) -> float:
    """Fraction of exact's pairs of C that ``result``'s C contains."""
    want = pair_keys(exact.pairs, n_reference)
    return float(np.isin(want, pair_keys(result.pairs, n_reference)).mean()) if want.size else 1.0


def truth_measures(result: RetrievalResult, query_gt: np.ndarray | None, reference_gt: np.ndarray | None,
                   radius: float) -> dict[str, Any]:
    """True pairs of C, covered query poses (of those with a reference pose within ``radius``) and
    seed precision, from the ground truth (planar positions, metres, world frame)."""
    if query_gt is None or reference_gt is None:
        return {"true_pairs": None, "covered": None, "coverable": None, "seed_precision": None}
    q, r = np.asarray(query_gt)[:, :2], np.asarray(reference_gt)[:, :2]
    from scipy.spatial import cKDTree

    coverable = np.zeros(q.shape[0], dtype=bool)
    near = cKDTree(r).query(q, k=1)[0]
    coverable[near < radius] = True
    def right(pairs: np.ndarray) -> np.ndarray:
        return np.linalg.norm(q[pairs[:, 0]] - r[pairs[:, 1]], axis=1) < radius if len(pairs) else np.zeros(0, bool)
    ok = right(result.pairs)
    covered = np.unique(result.pairs[ok, 0]).size
    seeds = right(result.seeds)
    return {"true_pairs": int(ok.sum()), "covered": covered / max(int(coverable.sum()), 1),
            "coverable": int(coverable.sum()), "seed_precision": float(seeds.mean()) if seeds.size else 0.0}


def memory(index: Any) -> dict[str, float]:
    """Bytes per reference image: the search structure, and the model shared by all images."""
    model = index.model_nbytes() if hasattr(index, "model_nbytes") else 0
    return {"index_bytes_per_image": index.index_nbytes() / index.size, "model_bytes_per_image": model / index.size}


def run_front_ends(front_ends: tuple[str, ...], config: Config, query: np.ndarray, reference: np.ndarray,
                   name: str = "reference") -> dict[str, tuple[Any, RetrievalResult]]:
    """(index, result) of every front-end on one query/reference pair (an index per front-end)."""
    out = {}
    for fe in front_ends:
        index = build_index(reference, config.replace(retrieval=fe), name)
        out[fe] = (index, index.search(query))
    return out


def _mean(values: list[Any]) -> float | None:
    kept = [float(v) for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def summarise_rows(rows: list[dict[str, Any]], front_ends: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Means over rows (tasks or session pairs) of every measure, per front-end."""
    keys = ("recall_of_exact", "true_pairs", "covered", "seed_precision", "ms_per_query", "seconds_fit",
            "seconds_search", "index_bytes_per_image", "model_bytes_per_image", "candidates_per_query")
    return {fe: {k: _mean([r[fe].get(k) for r in rows]) for k in keys} for fe in front_ends}


def measure_pair(front_ends: tuple[str, ...], results: dict[str, tuple[Any, RetrievalResult]], n_query: int,
                 n_reference: int, query_gt: Any, reference_gt: Any, radius: float) -> dict[str, Any]:
    exact = results["exact"][1]
    row: dict[str, Any] = {}
    for fe in front_ends:
        index, res = results[fe]
        row[fe] = {"recall_of_exact": recall_of_exact(res, exact, n_reference),
                   "ms_per_query": 1e3 * res.seconds_search / n_query, "seconds_fit": res.seconds_fit,
                   "seconds_search": res.seconds_search, "candidates_per_query": res.candidates_compared / n_query,
                   "correspondences": res.correspondences,
                   **memory(index), **truth_measures(res, query_gt, reference_gt, radius)}
    return row


# --- sections ---------------------------------------------------------------------------------------

def sessions_section(sessions: dict[str, Map], front_ends: tuple[str, ...], config: Config) -> dict[str, Any]:
    """Every ordered session pair; one index per (front-end, reference session), built once."""
    indexes = {(fe, name): build_index(s.descriptors, config.replace(retrieval=fe), name)
               for fe in front_ends for name, s in sessions.items()}
    rows = []
    for qname, rname in itertools.permutations(sessions, 2):
        query, ref = sessions[qname], sessions[rname]
        results = {fe: (indexes[fe, rname], indexes[fe, rname].search(query.descriptors, qname)) for fe in front_ends}
        row = measure_pair(front_ends, results, len(query), len(ref), query.ground_truth, ref.ground_truth,
                           config.match_radius_m)
        rows.append({"query": qname, "reference": rname, **row})
    return {"pairs": rows, "summary": summarise_rows(rows, front_ends),
            "sessions": {k: len(v) for k, v in sessions.items()}}


def task_dirs(data: tuple[str, ...], given: dict[str, Path], seed: int, scratch: Path,
              data_root: Path) -> dict[str, Path]:
    """A benchmark folder per data set: the given one, or one built now (skipped without its data)."""
    out = {}
    for name in data:
        if name in given:
            out[name] = given[name]
            continue
        from deformap.experiment.build import build_benchmark
        from deformap.experiment.sources import get_data_source

        folder_name = get_data_source(name).folder
        source = data_root / (folder_name or "")
        if folder_name is not None and not source.exists():
            print(f"tasks: {name}: shared data absent ({source.name}), skipped")
            continue
        folder = scratch / f"bench-{name}"
        start = time.perf_counter()
        build_benchmark(folder, data=name, seed=seed, data_dir=None if folder_name is None else source)
        print(f"tasks: built {name} in {time.perf_counter() - start:.0f} s")
        out[name] = folder
    return out


def tasks_section(folder: Path, front_ends: tuple[str, ...], config: Config) -> dict[str, Any]:
    """Every uncertain-scenario task of one benchmark folder."""
    from deformap.io.map import read_map as load_map

    manifest = json.loads((folder / "manifest.json").read_text())
    rows = []
    for task in manifest["tasks"]:
        if task["scenario"] != "uncertain":
            continue
        query, ref = load_map(folder / task["query"]), load_map(folder / task["reference"])
        results = run_front_ends(front_ends, config, query.descriptors, ref.descriptors, ref.name)
        rows.append({"task": task["id"], **measure_pair(front_ends, results, len(query), len(ref), query.ground_truth,
                                                        ref.ground_truth, config.match_radius_m)})
    return {"tasks": len(rows), "seed": manifest.get("seed"), "rows": rows, "summary": summarise_rows(rows, front_ends)}


def nordland_section(front_ends: tuple[str, ...], config: Config, data_root: Path,
                     tolerance: int = 1) -> dict[str, Any] | None:
    """Winter frames against summer frames (aligned: frame k's match is frame k); recall@k = the
    share of query frames with a reference frame within ``tolerance`` frames among their first k
    pairs of C."""
    folder = data_root / "nordland_64x32_summer_winter"
    if not (folder / "nordland_64x32_gray.npz").exists():
        return None
    from deformap.experiment.nordland import END_FRAME, FIRST_FRAME
    from deformap.features.patchnorm import patchnorm_descriptors
    from deformap.io.nordland import read_nordland

    data = read_nordland(folder)
    summer = patchnorm_descriptors(data.summer[FIRST_FRAME:END_FRAME])
    winter = patchnorm_descriptors(data.winter[FIRST_FRAME:END_FRAME])
    n = winter.shape[0]
    out: dict[str, Any] = {"queries": n, "references": int(summer.shape[0]), "dim": int(summer.shape[1]),
                           "tolerance_frames": tolerance}
    results = run_front_ends(front_ends, config, winter, summer, "summer")
    exact = results["exact"][1]
    for fe in front_ends:
        index, res = results[fe]
        hit = np.abs(res.pairs[:, 0] - res.pairs[:, 1]) <= tolerance
        # rank of each pair within its query's list (C is sorted by distance, ties by query)
        order = np.lexsort((np.arange(len(res.pairs)), res.pairs[:, 0]))
        q_sorted = res.pairs[order, 0]
        rank = np.empty(len(order), dtype=np.int64)
        rank[order] = np.arange(len(order)) - np.searchsorted(q_sorted, q_sorted, side="left")
        recall = {}
        for k in (1, 5, 10):
            recall[str(k)] = float(np.unique(res.pairs[hit & (rank < k), 0]).size / n)
        seeds = np.abs(res.seeds[:, 0] - res.seeds[:, 1]) <= tolerance
        out[fe] = {"recall_at": recall, "seed_precision": float(seeds.mean()) if seeds.size else 0.0,
                   "recall_of_exact": recall_of_exact(res, exact, summer.shape[0]),
                   "queries_with_candidates": res.queries_with_candidates, "seconds_fit": res.seconds_fit,
                   "seconds_search": res.seconds_search, **memory(index)}
    return out


def generated(images: int, references: int, dim: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reference descriptors from 64 latent factors of decreasing strength plus isotropic noise; the
    queries are noisy copies of the first ``images`` references in shuffled order (each query has
    a true counterpart). Returns (query, reference, truth) with ``truth[i]`` query i's reference."""
    rng = np.random.default_rng(seed)
    mixing = rng.standard_normal((64, dim)).astype(np.float32) / 8
    reference = np.empty((references, dim), dtype=np.float32)
    for start in range(0, references, 10_000):  # blocks bound the temporaries at 100k images
        stop = min(start + 10_000, references)
        latent = rng.standard_normal((stop - start, 64)).astype(np.float32) * np.linspace(3, 0.5, 64).astype(np.float32)
        reference[start:stop] = latent @ mixing + 0.3 * rng.standard_normal((stop - start, dim)).astype(np.float32)
    truth = rng.permutation(images)
    query = reference[truth] + 0.3 * rng.standard_normal((images, dim)).astype(np.float32)
    return query, reference, truth


def _pca_share(reference: np.ndarray, config: Config, total: float, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fit_pca(reference, config.retrieval.code_bits)
        best = min(best, time.perf_counter() - start)
    return best / total


def variants_of(front_ends: tuple[str, ...]) -> dict[str, dict[str, Any]]:
    """Config overrides per measured variant: every front-end with its defaults, and the other
    faiss indexes of ``ann``."""
    out: dict[str, dict[str, Any]] = {fe: {"retrieval": fe} for fe in front_ends}
    if "ann" in front_ends:
        out["ann-hnsw"] = {"retrieval": "ann", "ann_index": "hnsw"}
        out["ann-ivf"] = {"retrieval": "ann", "ann_index": "ivf"}
    return out


def faiss_flat_exact(query: np.ndarray, reference: np.ndarray, k: int, repeats: int) -> dict[str, float] | None:
    """Best exact search a user could call instead of the ``exact`` front-end: faiss's
    ``IndexFlatL2`` over the full descriptors (a float32 matrix product with a fused top-k, float32
    distances), best-of-``repeats`` wall and CPU seconds of its build (``add``) and search."""
    if importlib.util.find_spec("faiss") is None:
        return None
    import faiss

    best = {"seconds_fit": float("inf"), "seconds_search": float("inf"), "cpu_fit": float("inf"),
            "cpu_search": float("inf")}
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        index = faiss.IndexFlatL2(reference.shape[1])
        index.add(reference)
        fit_wall, fit_cpu = time.perf_counter() - wall, time.process_time() - cpu
        wall, cpu = time.perf_counter(), time.process_time()
        index.search(query, k)
        search_wall, search_cpu = time.perf_counter() - wall, time.process_time() - cpu
        for key, value in (("seconds_fit", fit_wall), ("cpu_fit", fit_cpu), ("seconds_search", search_wall),
                           ("cpu_search", search_cpu)):
            best[key] = min(best[key], value)
        del index
    best["seconds_total"] = best["seconds_fit"] + best["seconds_search"]
    return best


def scale_section(front_ends: tuple[str, ...], config: Config, images: int, references: int, dim: int,
                  thread_counts: tuple[int, ...], repeats: int) -> dict[str, Any]:
    """Every front-end (and the faiss index variants of ``ann``) on one generated retrieval:
    best-of-``repeats`` fit and search seconds (wall, and CPU of this process: all its threads)
    per thread count, recall of exact's top lists, top-1 recall of the planted counterpart; and
    faiss ``IndexFlatL2`` over the full descriptors, the fastest exact search at hand."""
    query, reference, truth = generated(images, references, dim)
    variants = variants_of(front_ends)
    out: dict[str, Any] = {"queries": images, "references": references, "dim": dim, "repeats": repeats,
                           "variants": list(variants)}
    for n_threads in thread_counts:
        with threads(n_threads):
            entry: dict[str, Any] = {}
            results: dict[str, RetrievalResult] = {}
            for name, overrides in variants.items():
                fit = search = cpu_fit = cpu_search = float("inf")
                for _ in range(repeats):
                    cpu = time.process_time()
                    index = build_index(reference, config.replace(**overrides))
                    cpu_fit = min(cpu_fit, time.process_time() - cpu)
                    cpu = time.process_time()
                    res = index.search(query)
                    cpu_search = min(cpu_search, time.process_time() - cpu)
                    fit, search = min(fit, res.seconds_fit), min(search, res.seconds_search)
                results[name] = res
                first = np.unique(res.pairs[:, 0], return_index=True)
                top1 = float((truth[first[0]] == res.pairs[first[1], 1]).sum() / images)
                entry[name] = {"seconds_fit": fit, "seconds_search": search, "seconds_total": fit + search,
                               "cpu_fit": cpu_fit, "cpu_search": cpu_search, "top1_recall": top1, **memory(index)}
                del index
            for name in variants:
                entry[name]["recall_of_exact"] = recall_of_exact(results[name], results["exact"], references)
            if "paper" in front_ends:
                entry["paper"]["pca_share"] = _pca_share(reference, config, entry["paper"]["seconds_total"], repeats)
            flat = faiss_flat_exact(query, reference, config.retrieval.per_query, repeats)
            if flat is not None:
                entry["faiss-flat"] = flat
            out[f"threads_{n_threads}"] = entry
    return out


# --- printing ----------------------------------------------------------------------------------------

def _f(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def print_summary(title: str, summary: dict[str, dict[str, Any]]) -> None:
    print(f"\n{title}")
    head = (f"{'front-end':>10} | {'recall':>6} | {'true/task':>9} | {'covered':>7} | {'seedP':>5} | {'ms/query':>8} | "
            f"{'build s':>7} | {'cand/q':>7} | {'B/image':>8} | {'model B/image':>13}")
    print(head)
    print("-" * len(head))
    for fe, s in summary.items():
        print(f"{fe:>10} | {_f(s['recall_of_exact'], '6.3f')} | {_f(s['true_pairs'], '9.1f')} | {_f(s['covered'], '7.3f')} | "
              f"{_f(s['seed_precision'], '5.3f')} | {_f(s['ms_per_query'], '8.3f')} | {_f(s['seconds_fit'], '7.3f')} | "
              f"{_f(s['candidates_per_query'], '7.0f')} | {_f(s['index_bytes_per_image'], '8.0f')} | "
              f"{_f(s['model_bytes_per_image'], '13.0f')}")


def print_nordland(nord: dict[str, Any], front_ends: tuple[str, ...]) -> None:
    print(f"\nNordland winter -> summer ({nord['queries']} x {nord['references']}, {nord['dim']}-d, hit within "
          f"{nord['tolerance_frames']} frame)")
    head = f"{'front-end':>10} | {'R@1':>5} {'R@5':>5} {'R@10':>5} | {'seedP':>5} | {'recall':>6} | {'fit s':>6} | {'search s':>8}"
    print(head)
    print("-" * len(head))
    for fe in front_ends:
        e = nord[fe]
        r = e["recall_at"]
        print(f"{fe:>10} | {r['1']:5.3f} {r['5']:5.3f} {r['10']:5.3f} | {e['seed_precision']:5.2f} | "
              f"{e['recall_of_exact']:6.3f} | {e['seconds_fit']:6.2f} | {e['seconds_search']:8.2f}")


def print_scale(scale: dict[str, Any], front_ends: tuple[str, ...]) -> None:
    print(f"\nscale: {scale['queries']} queries x {scale['references']} references x {scale['dim']}-d "
          f"(best of {scale['repeats']}; wall seconds, CPU seconds of all threads in brackets)")
    for key in (k for k in scale if k.startswith("threads_")):
        print(f"  {key.replace('_', ' ')}:")
        exact = scale[key]["exact"]
        for fe in scale["variants"]:
            e = scale[key][fe]
            extra = f", PCA {100 * e['pca_share']:.0f}% of it" if "pca_share" in e else ""
            print(f"    {fe:>10}: fit {e['seconds_fit']:7.3f} ({e['cpu_fit']:7.3f}) s  search {e['seconds_search']:7.3f} "
                  f"({e['cpu_search']:7.3f}) s  total {e['seconds_total']:7.3f} s{extra}; recall of exact "
                  f"{e['recall_of_exact']:.3f}, top-1 {e['top1_recall']:.3f}; search {exact['seconds_search'] / e['seconds_search']:.1f}x "
                  f"faster than exact (CPU {exact['cpu_search'] / e['cpu_search']:.1f}x)")
        flat = scale[key].get("faiss-flat")
        if flat is not None:
            print(f"    faiss IndexFlatL2 over the full descriptors (exact, float32): fit {flat['seconds_fit']:7.3f} "
                  f"({flat['cpu_fit']:7.3f}) s  search {flat['seconds_search']:7.3f} ({flat['cpu_search']:7.3f}) s")


# --- main ---------------------------------------------------------------------------------------------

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
    parser.add_argument("--seed", type=int, default=0, help="seed of the world and the benchmark builds (default 0)")
    parser.add_argument("--world", type=Path, default=None, help="folder of session map files instead of the built world")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON output (default benchmarks/results/retrieval.json)")
    parser.add_argument("--front-ends", default=None, help="comma-separated front-ends (default: all available)")
    parser.add_argument("--data", default=",".join(TASK_DATA), help="benchmark data sets of the tasks section")
    parser.add_argument("--bench", action="append", default=[], metavar="DATA=DIR",
                        help="reuse a benchmark folder built by 'deformap bench --build' for DATA")
    parser.add_argument("--data-root", type=Path, default=SHARED,
                        help="the shared data folder (default ../shared/data beside the repository)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per timing in the scale section (best kept)")
    for section in ("sessions", "tasks", "nordland", "scale"):
        parser.add_argument(f"--no-{section}", action="store_true", help=f"skip the {section} section")
    parser.add_argument("--scale-100k", action="store_true", help="also time a 100,000-image reference")
    args = parser.parse_args(argv)
    front_ends = tuple(args.front_ends.split(",")) if args.front_ends else available_front_ends()
    if "exact" not in front_ends:
        front_ends = ("exact", *front_ends)  # the reference every measure is taken against
    config = Config()
    start = time.perf_counter()
    result: dict[str, Any] = {"front_ends": list(front_ends), "config": config.to_dict(), "seed": args.seed,
                              "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS")}
    if not args.no_sessions:
        result["sessions"] = sessions_section(load_sessions(args.world, args.seed), front_ends, config)
        print_summary(f"whole sessions ({len(result['sessions']['pairs'])} ordered pairs, means)",
                      result["sessions"]["summary"])
    if not args.no_tasks:
        given = dict(item.split("=", 1) for item in args.bench)
        with tempfile.TemporaryDirectory() as scratch:
            dirs = task_dirs(tuple(d for d in args.data.split(",") if d), {k: Path(v) for k, v in given.items()},
                             args.seed, Path(scratch), args.data_root)
            result["tasks"] = {}
            for name, folder in dirs.items():
                result["tasks"][name] = tasks_section(folder, front_ends, config)
                print_summary(f"benchmark tasks: {name} ({result['tasks'][name]['tasks']} tasks, uncertain scenario, "
                              f"seed {result['tasks'][name]['seed']}, means per task)", result["tasks"][name]["summary"])
    if not args.no_nordland:
        result["nordland"] = nordland_section(front_ends, config, args.data_root)
        if result["nordland"]:
            print_nordland(result["nordland"], front_ends)
    if not args.no_scale:
        result["scale"] = scale_section(front_ends, config, 2_600, 2_600, 4_096, (1, 2), args.repeats)
        print_scale(result["scale"], front_ends)
    if args.scale_100k:
        result["scale_100k"] = scale_section(front_ends, config, 1_000, 100_000, 4_096, (1,), 1)
        print_scale(result["scale_100k"], front_ends)
    result["total_seconds"] = time.perf_counter() - start
    write_json(args.out, result)
    print(f"\nwrote {args.out} (total {result['total_seconds']:.0f} s)")


if __name__ == "__main__":
    main()
