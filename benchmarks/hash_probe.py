"""The paper's hash-table probe, ours against faiss ``IndexBinaryHash`` (docs/retrieval.md, "Hash
table: ours, not faiss").

On every ordered pair of the synthetic world's sessions and on a stress case of clustered codes
where the bucket cap bites, it times the probe step alone (best of 7, one thread each: faiss's
``nflip`` probing with a range search, the cap applied afterwards since faiss has none) and checks
that both give the same candidates.

Usage (from the repository root):
    PYTHONPATH=src python benchmarks/hash_probe.py [--seed 0] [--out FILE]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # before numpy
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from deformap.atomic import write_json  # noqa: E402
from deformap.config import Config  # noqa: E402
from deformap.retrieval import build_index  # noqa: E402
from deformap.retrieval.hashtable import HashTable  # noqa: E402

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "hash_probe.json"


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


def probe_comparison(table: HashTable, reference_codes: np.ndarray, query_codes: np.ndarray, config: Config,
                     repeats: int = 7) -> dict[str, Any]:
    """Best-of-``repeats`` seconds of the probe step, ours vs faiss (the machine is shared: the
    minimum is the least disturbed run)."""
    ours_s = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        ours = table.probe(query_codes, config.retrieval.hamming_radius, config.retrieval.bucket_cap)
        ours_s = min(ours_s, time.perf_counter() - start)
    best = None
    for _ in range(repeats):
        got = _faiss_probe(table, reference_codes, query_codes, config.retrieval.hamming_radius, config.retrieval.bucket_cap)
        if got is None:
            return {"ours_s": ours_s, "faiss_s": None, "same_candidates": None}
        best = got if best is None or got[0] < best[0] else best
    if best is None:
        raise ValueError("repeats must be at least 1")
    same = best[1] == set(zip(ours.query.tolist(), ours.reference.tolist()))
    return {"ours_s": ours_s, "faiss_s": best[0], "same_candidates": same, "candidates": int(ours.query.size),
            "faiss_enumerated": best[2]}


def stress_codes(seed: int = 0, references: int = 26_000, queries: int = 2_600) -> tuple[np.ndarray, np.ndarray]:
    """Codes piled into 60 clusters (so many buckets exceed the cap): where the cap matters."""
    rng = np.random.default_rng(seed)
    centres = rng.integers(0, 2**20, 60)
    ref = centres[rng.integers(0, 60, references)] ^ ((1 << rng.integers(0, 20, references)) * (rng.random(references) < 0.3))
    qry = ref[rng.integers(0, references, queries)] ^ (1 << rng.integers(0, 20, queries))
    return ref.astype(np.int64), qry.astype(np.int64)


def run(sessions: dict[str, Any], config: Config) -> dict[str, Any]:
    indexes = {name: build_index(s.descriptors, config.replace(retrieval="paper"), name) for name, s in sessions.items()}
    rows = []
    for qname, rname in itertools.permutations(sessions, 2):
        index = indexes[rname]
        codes = index.projection.encode(sessions[qname].descriptors)
        rows.append({"query": qname, "reference": rname, **probe_comparison(index.table, index.codes, codes, config)})
    ref_codes, qry_codes = stress_codes()
    table = HashTable.build(ref_codes, 20)
    stress = {"references": int(ref_codes.size), "queries": int(qry_codes.size),
              "oversized_buckets": table.oversized(config.retrieval.bucket_cap),
              **probe_comparison(table, ref_codes, qry_codes, config.replace(code_bits=20))}
    return {"pairs": rows, "stress": stress}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--world", type=Path, default=None, help="folder of session map files instead of the built world")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)
    if args.world is not None:
        from deformap.io.map import read_map

        sessions = {f.stem: read_map(f) for f in sorted(args.world.glob("*.npz"))}
    else:
        from deformap.synthetic.world import build_world

        sessions = dict(build_world(seed=args.seed).sessions)
    result = run(sessions, Config())
    ms = [1e3 * r["ours_s"] for r in result["pairs"]]
    fs = [1e3 * r["faiss_s"] for r in result["pairs"] if r["faiss_s"] is not None]
    print(f"session pairs: ours {np.mean(ms):.2f} ms, faiss {np.mean(fs) if fs else float('nan'):.2f} ms per "
          f"probe of all queries (mean); same candidates: {all(r['same_candidates'] for r in result['pairs'])}")
    s = result["stress"]
    print(f"stress ({s['references']} references, {s['oversized_buckets']} buckets over the cap): ours "
          f"{1e3 * s['ours_s']:.2f} ms, faiss {'-' if s['faiss_s'] is None else format(1e3 * s['faiss_s'], '.2f')} ms, "
          f"same candidates {s['same_candidates']}")
    write_json(args.out, result)


if __name__ == "__main__":
    main()
