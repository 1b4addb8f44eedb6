"""Fuzz the four file readers (map, match, descriptors, config) with corrupted and random inputs.

    python benchmarks/fuzz.py [--examples 100000] [--seed 0] [--cli 400] [--json out/fuzz.json]

Each example is a corrupted copy of a small valid file (:func:`deformap.testing.fuzzing.mutate`)
or a well-formed file with random field values (:func:`deformap.testing.fuzzing.random_fields`),
in equal parts, spread evenly over the readers. A reader must return or raise bad input
(``InputError``, the CLI's exit 2); anything else is a crash and is listed with the seed of its
example so it can be replayed. ``--cli N`` also runs N of the examples through the command line
(``deformap evaluate``/``retrieve`` in this process) and checks the exit code is 0 or 2 with no
traceback. Prints a table and writes the counts, crashes and seconds to JSON.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from deformap.testing.fuzzing import KINDS, judge, mutate, random_fields, valid_examples


def example(kind: str, valid: bytes, seed: int) -> bytes:
    """The example of ``kind`` drawn from ``seed`` (even seeds corrupt bytes, odd ones randomise fields)."""
    rng = np.random.default_rng(seed)
    return mutate(valid, rng) if seed % 2 == 0 else random_fields(kind, valid, rng)


def _cli_check(kind: str, bad: Path, work: Path) -> str | None:
    """Run one command on ``bad`` in this process; a crash description, or None for exit 0/2."""
    from deformap.cli.app import main

    q, m = work / "map.npz", work / "match.json"
    out = work / "cli_out.json"
    argv = {
        "map": ["retrieve", bad, q, "--json", out, "--retrieval", "exact"],
        "match": ["evaluate", bad, q, q, "--json", out],
        "descriptors": ["features", work / "img.txt", "--map", q, "-o", work / "cli_map.npz", "--no-cache"],
        "config": ["evaluate", m, q, q, "--json", out, "--config", bad],
    }[kind]
    if kind == "descriptors":  # the descriptor file reaches the CLI through import --descriptors
        argv = ["import", work / "traj.csv", "--descriptors", bad, "-o", work / "cli_map.npz", "--no-cache"]
    err = io.StringIO()
    code = None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            main([str(a) for a in argv])
        except SystemExit as exc:
            code = exc.code
    text = err.getvalue()
    if code not in (0, 2) or "Traceback" in text:
        return f"exit {code}: {text.strip().splitlines()[-1] if text.strip() else ''}"
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=100_000, help="inputs in all, spread over the readers")
    parser.add_argument("--seed", type=int, default=0, help="first example seed")
    parser.add_argument("--cli", type=int, default=400, help="examples also run through the command line")
    parser.add_argument("--json", type=Path, default=Path("out/fuzz.json"))
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="deformap-fuzz-") as tmp:
        work = Path(tmp)
        valid = valid_examples(work)
        _cli_fixtures(work)
        counts = {k: {"tried": 0, "crashes": 0, "cli_tried": 0, "cli_crashes": 0} for k in KINDS}
        crashes: list[dict[str, object]] = []
        cli_every = max(args.examples // max(args.cli, 1), 1) if args.cli else 0  # per reader: every k-th of its own
        start = time.perf_counter()
        for n in range(args.examples):
            kind = KINDS[n % len(KINDS)]
            seed = args.seed + n
            data = example(kind, valid[kind], seed)
            path = work / f"bad_{kind}{'.json' if kind in ('match', 'config') else '.npz'}"
            path.write_bytes(data)
            counts[kind]["tried"] += 1
            problem = judge(kind, path)
            if problem is not None:
                counts[kind]["crashes"] += 1
                crashes.append({"reader": kind, "seed": seed, "problem": problem[:300]})
            if cli_every and (n // len(KINDS)) % cli_every == 0:
                counts[kind]["cli_tried"] += 1
                problem = _cli_check(kind, path, work)
                if problem is not None:
                    counts[kind]["cli_crashes"] += 1
                    crashes.append({"reader": kind, "seed": seed, "cli": True, "problem": problem[:300]})
            if (n + 1) % 10_000 == 0:
                print(f"  {n + 1} examples, {len(crashes)} crashes, {time.perf_counter() - start:.0f} s",
                      file=sys.stderr)
        seconds = time.perf_counter() - start

    print(f"{'reader':<12} {'tried':>8} {'crashes':>8} {'via CLI':>8} {'CLI crashes':>12}")
    for kind, c in counts.items():
        print(f"{kind:<12} {c['tried']:>8} {c['crashes']:>8} {c['cli_tried']:>8} {c['cli_crashes']:>12}")
    total = sum(c["tried"] for c in counts.values())
    print(f"{'all':<12} {total:>8} {sum(c['crashes'] for c in counts.values()):>8} "
          f"{sum(c['cli_tried'] for c in counts.values()):>8} {sum(c['cli_crashes'] for c in counts.values()):>12}"
          f"   in {seconds:.1f} s (seeds {args.seed}..{args.seed + args.examples - 1})")
    for c in crashes[:20]:
        print(f"  crash: {c}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    from deformap.atomic import write_json

    write_json(args.json, {"examples": total, "seed": args.seed, "seconds": round(seconds, 2),
                           "readers": counts, "crashes": crashes[:1000], "crash_count": len(crashes)})
    print(f"wrote {args.json}")
    raise SystemExit(1 if crashes else 0)


def _cli_fixtures(work: Path) -> None:
    """Files the command-line checks pair with the bad input (a trajectory for ``import``)."""
    from deformap.io.map import read_map

    m = read_map(work / "map.npz")
    rows = [f"{i:.1f},{x:.6f},{y:.6f},{t:.6f}" for i, (x, y, t) in enumerate(m.poses)]
    (work / "traj.csv").write_text("t,x,y,theta\n" + "\n".join(rows) + "\n")


if __name__ == "__main__":
    main()
