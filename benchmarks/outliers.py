"""Robust loop selection on the standard 2-D pose graphs with false loops added on purpose (the
Vertigo protocol of Sünderhauf and Protzel; our own generator, ``deformap.posegraph2d.outliers``).

    PYTHONPATH=src python benchmarks/outliers.py --graphs manhattanOlson3500 ringCity \
        --settings random:500 local:300 grouped:200 --seeds 1 --json out/outliers/table.json

    PYTHONPATH=src python benchmarks/outliers.py --graphs ring intel manhattanOlson3500 ringCity \
        --methods cycle-gate dcs none --counts 0 100 500 1000 --seeds 1 2 \
        --json out/outliers/sweep.json --plot out/outliers/sweep.png

Per graph, method and setting (kind, false-loop count, generator seed): loop precision and recall
(the appended loops are the false ones; the file's own loops count as true), ATE (metres, RMS
after one SE(2) alignment of positions) against the ground truth where the data folder has it and
against the outlier-free solve (least squares over the file's own loops, the same solver), wall
and CPU seconds of the method alone (``time.process_time``); the JSON is rewritten after every
row, so an interrupted run keeps its rows. ``--shares`` gives counts as
fractions of the graph's true loops instead. Prints a markdown table, writes JSON (with the seeds
and parameters) and, with ``--plot``, a figure: ATE against the outlier-free solve over the
false-loop count, one panel per graph and kind, one line per method (mean over seeds).
Ground truth: M3500's node file; ring and ringCity's pose files; City10000's noise-free odometry
chained from pose 0 (isam_groundtruth); Intel has none.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from deformap.geometry import se2
from deformap.atomic import write_json
from deformap.posegraph2d.files import read_pose_graph
from deformap.posegraph2d.methods import method_names
from deformap.posegraph2d.outliers import KINDS, add_false_loops
from deformap.posegraph2d.params import SolveParams
from deformap.posegraph2d.solve import solve_graph
from deformap.trajectory_error import align_se2

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data" / "pose_graphs_2d"
GRAPHS = ("manhattanOlson3500", "ringCity", "ring", "intel", "city10000")


def ground_truth(name: str, data: Path) -> np.ndarray | None:
    """(N, 3) true poses of a graph, or None where the data folder has none."""
    v = data / "vertigo"
    if name == "manhattanOlson3500":
        return np.loadtxt(v / "manhattanOlson3500_nodes_groundTruth.dat")
    if name in ("ring", "ringCity"):
        return np.loadtxt(v / f"{name}_groundTruth_poses.txt")[:, 1:]
    if name == "city10000":
        rows = np.loadtxt(data / "isam_groundtruth" / "city10000_groundtruth.txt", usecols=range(1, 6))
        odo = rows[rows[:, 1] == rows[:, 0] + 1]
        odo = odo[np.argsort(odo[:, 0])]
        return se2.integrate(odo[:, 2:5])
    return None


def ate(poses: np.ndarray, truth: np.ndarray) -> float:
    """RMS position error (metres) after the SE(2) least-squares alignment of ``poses`` onto ``truth``."""
    t = align_se2(poses, truth)
    r = se2.transform_points(t, poses[:, :2]) - truth[:, :2]
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1))))


def run(graphs: list[str], methods: list[str], settings: list[tuple[str, int | float]], seeds: list[int],
        data: Path, params: SolveParams, progress: Path | None = None) -> dict[str, Any]:
    """Every graph x setting x seed x method (module docstring); with ``progress``, the result so
    far is written there after every row (a long run interrupted keeps what it measured)."""
    rows: list[dict[str, Any]] = []
    clean_info: dict[str, Any] = {}
    result = {"graphs": clean_info, "rows": rows, "methods": methods, "seeds": seeds,
              "settings": [[k, a] for k, a in settings], "config": {"solve": params.to_dict()}}
    for name in graphs:
        graph = read_pose_graph(data / "vertigo" / f"{name}.g2o")
        truth = ground_truth(name, data)
        clean = solve_graph(graph, "none", params)
        clean_info[name] = {"poses": len(graph), "true_loops": len(graph.loops),
                            "ate_clean_m": None if truth is None else ate(clean.selection.poses, truth),
                            "clean_cpu_seconds": clean.cpu_seconds}
        print(f"# {name}: {len(graph)} poses, {len(graph.loops)} loops, outlier-free ATE "
              f"{clean_info[name]['ate_clean_m']}", file=sys.stderr, flush=True)
        for kind, amount in settings:
            count = int(round(amount * len(graph.loops))) if isinstance(amount, float) else amount
            for seed in seeds:
                spoiled = add_false_loops(graph, kind, count, seed) if count else None
                g = spoiled.graph if spoiled else graph
                is_false = spoiled.is_false if spoiled else np.zeros(len(graph.loops), dtype=bool)
                for method in methods:
                    solved = solve_graph(g, method, params)
                    inlier = solved.selection.inlier
                    tp = int((inlier & ~is_false).sum())
                    row = {"graph": name, "kind": kind, "count": int(is_false.sum()),
                           "share": float(is_false.sum() / len(graph.loops)), "seed": seed, "method": method,
                           "precision": tp / max(1, int(inlier.sum())), "recall": tp / max(1, int((~is_false).sum())),
                           "false_kept": int((inlier & is_false).sum()), "true_dropped": int((~inlier & ~is_false).sum()),
                           "ate_m": None if truth is None else ate(solved.selection.poses, truth),
                           "ate_vs_clean_m": ate(solved.selection.poses, clean.selection.poses),
                           "seconds": solved.seconds, "cpu_seconds": solved.cpu_seconds,
                           "details": solved.selection.details}
                    rows.append(row)
                    print(_line(row), file=sys.stderr, flush=True)
                    if progress is not None:
                        write_json(progress, result)
    return result


def _fmt(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def _line(r: dict[str, Any]) -> str:
    return (f"{r['graph']} {r['kind']} {r['count']} seed {r['seed']} {r['method']}: P {r['precision']:.4f} "
            f"R {r['recall']:.4f} ATE {_fmt(r['ate_m'])} vs clean {_fmt(r['ate_vs_clean_m'])} "
            f"{r['seconds']:.1f} s ({r['cpu_seconds']:.1f} s CPU)")


def _note(r: dict[str, Any]) -> str:
    """What the table must say beside a row's numbers: a search that stopped at its budget."""
    if r["details"].get("clique_exact") is False:
        return f"clique search stopped at the budget ({r['details']['cliques_enumerated']} maximal cliques)"
    return ""


def table(result: dict[str, Any]) -> str:
    """Markdown: one row per graph, setting, seed and method."""
    lines = ["| graph | false loops | seed | method | precision | recall | ATE (m) | clean ATE (m) | "
             "ATE vs clean (m) | s | CPU s | note |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        clean = result["graphs"][r["graph"]]["ate_clean_m"]
        lines.append(f"| {r['graph']} | {r['count']} {r['kind']} ({r['share']:.2f}) | {r['seed']} | {r['method']} | "
                     f"{r['precision']:.4f} | {r['recall']:.4f} | {_fmt(r['ate_m'])} | {_fmt(clean)} | "
                     f"{_fmt(r['ate_vs_clean_m'])} | {r['seconds']:.1f} | {r['cpu_seconds']:.1f} | {_note(r)} |")
    return "\n".join(lines)


def plot(result: dict[str, Any], path: Path) -> None:
    """ATE against the outlier-free solve over the false-loop count: a panel per graph and kind."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    graphs = list(dict.fromkeys(r["graph"] for r in rows))
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    fig, axes = plt.subplots(len(graphs), len(kinds), figsize=(4 * len(kinds), 3 * len(graphs)), squeeze=False)
    for gi, g in enumerate(graphs):
        for ki, k in enumerate(kinds):
            ax = axes[gi][ki]
            for m in result["methods"]:
                pts = sorted({r["count"] for r in rows if r["graph"] == g and r["kind"] == k and r["method"] == m})
                ys = [np.mean([r["ate_vs_clean_m"] for r in rows if r["graph"] == g and r["kind"] == k
                               and r["method"] == m and r["count"] == c]) for c in pts]
                if pts:
                    ax.plot(pts, np.maximum(ys, 1e-4), marker="o", label=m)
            ax.set_yscale("log")
            ax.set_title(f"{g}, {k}")
            ax.set_xlabel("false loops")
            ax.set_ylabel("ATE vs outlier-free (m)")
            ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _setting(text: str) -> tuple[str, int]:
    kind, _, count = text.partition(":")
    if kind not in KINDS or not count.isdigit():
        raise argparse.ArgumentTypeError(f"expected KIND:COUNT with KIND one of {', '.join(KINDS)}, got {text!r}")
    return kind, int(count)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--graphs", nargs="+", choices=GRAPHS, default=["manhattanOlson3500", "ringCity"])
    parser.add_argument("--methods", nargs="+", choices=method_names(), default=list(method_names()))
    parser.add_argument("--settings", nargs="+", type=_setting, default=None,
                        help="KIND:COUNT pairs (default: random:500 local:300 grouped:200)")
    parser.add_argument("--counts", nargs="+", type=int, default=None, help="counts, each for every kind")
    parser.add_argument("--shares", nargs="+", type=float, default=None,
                        help="counts as fractions of the graph's true loops, each for every kind")
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[1])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--json", type=Path, required=True)
    parser.add_argument("--plot", type=Path, default=None)
    args = parser.parse_args(argv)
    settings: list[tuple[str, int | float]]
    if args.counts is not None:
        settings = [(k, c) for k in args.kinds for c in args.counts]
    elif args.shares is not None:
        settings = [(k, float(s)) for k in args.kinds for s in args.shares]
    else:
        settings = list(args.settings or [("random", 500), ("local", 300), ("grouped", 200)])
    started = time.perf_counter()
    result = run(args.graphs, args.methods, settings, args.seeds, args.data, SolveParams(), progress=args.json)
    result["wall_seconds"] = time.perf_counter() - started
    print(table(result))
    write_json(args.json, result)
    if args.plot is not None:
        plot(result, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
