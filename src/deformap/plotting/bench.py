"""Benchmark figures: per-task F@1 (the paper's Figs. D and E) and a 3x3 gallery of tasks, each
drawn as naive / single / multiple / ground truth (the paper's Fig. B)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from deformap.plotting import save_figure  # noqa: E402

METHOD_STYLE = {"naive": ("tab:gray", "o"), "single": ("tab:blue", "s"), "multiple": ("tab:red", "^")}
QUERY_COLOUR = "tab:orange"
REFERENCE_COLOUR = "firebrick"
LINK_COLOUR = "tab:blue"


def plot_per_task_f1(results: list[dict[str, Any]], scenario: str, path: Path) -> Path:
    """One point per task and method: F-measure of the top-ranked hypothesis (F@1)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9, 3.6))
    x = np.arange(len(results))
    for method, (colour, marker) in METHOD_STYLE.items():
        y = [r["methods"][method]["f_measure"]["1"] for r in results if method in r["methods"]]
        if len(y) == len(results):
            ax.scatter(x, y, s=16, c=colour, marker=marker, label=method, alpha=0.8)
    pairs = [(r["task"].get("query_session"), r["task"].get("reference_session")) for r in results]
    for k in range(1, len(pairs)):
        if pairs[k] != pairs[k - 1]:
            ax.axvline(k - 0.5, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("task (grouped by session pair)")
    ax.set_ylabel("F-measure of the top hypothesis")
    ax.set_ylim(-0.03, 1.22)  # headroom for the legend above the points
    ax.set_yticks([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_title(f'Map-matching quality per task ("{scenario} map" scenario)')
    ax.legend(loc="upper center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _draw(ax: Any, q: np.ndarray, r: np.ndarray, corr: np.ndarray, title: str) -> None:
    ax.plot(r[:, 0], r[:, 1], color=REFERENCE_COLOUR, lw=1.0)
    ax.plot(q[:, 0], q[:, 1], color=QUERY_COLOUR, lw=1.0)
    qi = np.flatnonzero(corr >= 0)[::10]  # every 10th link keeps the panel readable
    if qi.size:
        seg_x = np.stack([q[qi, 0], r[corr[qi], 0]])
        seg_y = np.stack([q[qi, 1], r[corr[qi], 1]])
        ax.plot(seg_x, seg_y, color=LINK_COLOUR, lw=0.8, alpha=0.9)
    ax.set_title(title, fontsize=6, pad=2)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xticks([])
    ax.set_yticks([])


def pick_gallery(results: list[dict[str, Any]], count: int = 9) -> list[dict[str, Any]]:
    """One task per session pair (the first of each), up to ``count``, in manifest order."""
    seen: set[tuple[Any, Any]] = set()
    out = []
    for r in results:
        key = (r["task"].get("query_session"), r["task"].get("reference_session"))
        if key in seen:
            continue
        seen.add(key)
        out.append(r)
        if len(out) == count:
            break
    if len(out) < count:  # fewer session pairs than panels: fill with further tasks
        out += [r for r in results if r not in out][: count - len(out)]
    return out


def plot_gallery(bench_dir: Path, results: list[dict[str, Any]], path: Path) -> Path:
    """3x3 tasks, each as 2x2 panels: naive, single, multiple (top hypotheses) and ground truth."""
    from deformap import se2
    from deformap.evaluation import ground_truth_correspondences
    from deformap.mapfile import load_map

    path.parent.mkdir(parents=True, exist_ok=True)
    chosen = pick_gallery(results)
    fig = plt.figure(figsize=(12, 12))
    cells = fig.subfigures(3, 3, wspace=0.02, hspace=0.02)
    for cell, r in zip(np.ravel(cells), chosen):
        axes = cell.subplots(2, 2)
        for ax, method in zip(axes.ravel()[:3], ("naive", "single", "multiple")):
            top = r["methods"].get(method, {}).get("top")
            if top is None:
                ax.set_axis_off()
                continue
            f1 = r["methods"][method]["f_measure"]["1"]
            _draw(ax, np.asarray(top["merged_query"]), np.asarray(top["merged_reference"]),
                  np.asarray(top["correspondences"], dtype=np.int64), f"{method} F={f1:.2f}")
        query = load_map(Path(bench_dir) / r["task"]["query"])
        reference = load_map(Path(bench_dir) / r["task"]["reference"])
        radius = float(r["config"]["match_radius_m"])
        gt_corr = ground_truth_correspondences(query.ground_truth, reference.ground_truth, radius)
        # ground truth seen from the reference's first pose, the frame the hypotheses are drawn in
        to_ref = se2.inverse(reference.ground_truth[0])
        _draw(axes[1, 1], se2.compose(to_ref, query.ground_truth), se2.compose(to_ref, reference.ground_truth),
              gt_corr, "ground truth")
        t = r["task"]
        cell.suptitle(f"query:{t.get('query_session')}, ref:{t.get('reference_session')}", fontsize=8, y=0.02, va="bottom")
    for cell in np.ravel(cells)[len(chosen):]:
        cell.set_facecolor("white")
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path
