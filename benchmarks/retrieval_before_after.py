"""Retrieval before and after a change, side by side: the same generated 2,600 x 2,600 x 4,096-d
retrieval with the code under ``--baseline-src`` and with this checkout's ``src``, each front-end
in a fresh process per code version, one after the other in one run (so both see the same
machine load). Prints best-of-``--repeats`` CPU and wall seconds of fit and search, and whether
both versions return the same pairs.

Usage (from the repository root; the baseline is any older checkout's ``src`` folder, e.g. from
``git archive <commit> src | tar -x -C /some/dir``):
    python benchmarks/retrieval_before_after.py --baseline-src /some/dir/src [--front-ends exact,ann,paper]
        [--threads 1] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, sys, time
import numpy as np
from threadpoolctl import threadpool_limits
sys.path.insert(0, sys.argv[5])
from retrieval import generated
from deformap.config import Config
from deformap.retrieval import build_index
front_end, threads, repeats, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
try:
    import faiss
    faiss.omp_set_num_threads(threads)
except ImportError:
    pass
query, reference, _ = generated(2_600, 2_600, 4_096)
best = {}
with threadpool_limits(threads):
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        index = build_index(reference, Config().replace(retrieval=front_end))
        fit = (time.perf_counter() - wall, time.process_time() - cpu)
        wall, cpu = time.perf_counter(), time.process_time()
        result = index.search(query)
        search = (time.perf_counter() - wall, time.process_time() - cpu)
        for key, value in zip(("fit_wall", "fit_cpu", "search_wall", "search_cpu"), fit + search):
            best[key] = min(best.get(key, float("inf")), value)
np.save(out, result.pairs)
print(json.dumps(best))
"""


def run(src: Path, front_end: str, threads: int, repeats: int, pairs_file: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
    done = subprocess.run([sys.executable, "-c", CHILD, front_end, str(threads), str(repeats), str(pairs_file),
                           str(REPO / "benchmarks")], env=env, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline-src", type=Path, required=True, help="the older code's src folder")
    parser.add_argument("--front-ends", default="exact,ann,paper")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    import numpy as np

    with tempfile.TemporaryDirectory() as scratch:
        for front_end in args.front_ends.split(","):
            rows = {}
            for label, src in (("before", args.baseline_src), ("now", REPO / "src")):
                pairs = Path(scratch) / f"{label}-{front_end}.npy"
                rows[label] = (run(src, front_end, args.threads, args.repeats, pairs), np.load(pairs))
            (b, pb), (n, pn) = rows["before"], rows["now"]
            same = "identical pairs" if np.array_equal(pb, pn) else (
                f"{len(set(map(tuple, pb.tolist())) & set(map(tuple, pn.tolist())))} of {len(pb)} pairs in common")
            print(f"{front_end:>10}: search CPU {b['search_cpu']:.3f} -> {n['search_cpu']:.3f} s "
                  f"({b['search_cpu'] / n['search_cpu']:.1f}x), fit CPU {b['fit_cpu']:.3f} -> {n['fit_cpu']:.3f} s, "
                  f"wall search {b['search_wall']:.3f} -> {n['search_wall']:.3f} s; {same}")


if __name__ == "__main__":
    main()
