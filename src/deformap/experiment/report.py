"""The benchmark report: the paper's Tables C and D layout, the paper's own numbers beside ours,
the qualitative findings checked, the per-task F@1 figures (the paper's Figs. D/E) and a 3x3
gallery of example tasks (the paper's Fig. B).

Writes ``DIR/results.json``, ``DIR/report.md`` and ``DIR/figures/*.png``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from deformap.atomic import write_json, write_text
from deformap.experiment.build import SCENARIOS
from deformap.experiment.run import load_results, task_file
from deformap.config import Config
from deformap.experiment.accuracy import aggregate_diagnostics, diagnostics_markdown
from deformap.experiment.own_ceilings import own_ceilings, own_ceilings_markdown
from deformap.kinds import Scenario
from deformap.experiment.summary import method_means, prf_table

PAPER_CITATION = (
    'K. Tanaka, "Deformable Map Matching for Uncertain Loop-Less Maps" (NCLT benchmark, 100 tasks), '
    "Tables C and D"
)
_P = "precision"
_R = "recall"
_F = "f_measure"


def _row(p: list[float], r: list[float], f: list[float]) -> dict[str, dict[str, float]]:
    keys = ("1", "2", "5", "10")
    return {_P: dict(zip(keys, p)), _R: dict(zip(keys, r)), _F: dict(zip(keys, f))}


PAPER_RESULTS: dict[str, dict[str, dict[str, dict[str, float]]]] = {
    "uncertain": {
        "naive": _row([.54, .51, .51, .49], [.18, .16, .16, .15], [.25, .22, .22, .21]),
        "single": _row([.72, .71, .69, .67], [.57, .55, .51, .46], [.63, .61, .58, .53]),
        "multiple": _row([.73, .73, .73, .73], [.63, .62, .62, .61], [.67, .66, .66, .66]),
    },
    "precise": {
        "naive": _row([.54, .52, .51, .50], [.19, .18, .17, .18], [.25, .25, .23, .24]),
        "single": _row([.68, .68, .68, .68], [.41, .41, .41, .41], [.49, .49, .49, .49]),
        "multiple": _row([.68, .68, .68, .68], [.41, .41, .41, .41], [.49, .49, .49, .49]),
    },
}
"""The paper's mean quality over its 100 NCLT tasks (docs/design.md, "Benchmark"), for comparison only."""

SIMILAR_F = 0.05
"""Two F-measures within this are "about equal" (single ≈ multiple; multiple insensitive to X)."""


def task_pair_id(task: dict[str, Any]) -> str:
    """The query/reference pair a task belongs to (its id less the scenario, where no "pair" key)."""
    if "pair" in task:
        return str(task["pair"])
    tid, sc = str(task["id"]), str(task.get("scenario", ""))
    for sep in ("_", "-"):
        if sc and tid.endswith(sep + sc):
            return tid[: -len(sc) - 1]
    return tid


def result_methods(results: list[dict[str, Any]]) -> tuple[str, ...]:
    """The methods every task result has, registered ones first in registration order, then the
    others (a run by a method registered elsewhere) in the order of the first result."""
    from deformap.methods import method_names

    if not results:
        return ()
    common = set(results[0]["methods"]).intersection(*(r["methods"] for r in results[1:]))
    registered = [m for m in method_names() if m in common]
    return tuple(registered + [m for m in results[0]["methods"] if m in common and m not in registered])


def aggregate(results: list[dict[str, Any]], methods: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Per scenario and method: the mean over tasks (``{"scenarios": {sc: {"tasks", "methods"}}}``).

    ``methods`` defaults to :func:`result_methods` (those every result has)."""
    methods = result_methods(results) if methods is None else methods
    scenarios: dict[str, Any] = {}
    for sc in SCENARIOS:
        rs = [r for r in results if r["task"]["scenario"] == sc]
        if rs:
            scenarios[sc] = {"tasks": len(rs), "methods": method_means(rs, methods)}
            diagnostics = aggregate_diagnostics(rs, methods)
            if diagnostics:
                diagnostics.update(own_ceilings(rs, methods))
                scenarios[sc]["diagnostics"] = diagnostics
    return scenarios


def findings(scenarios: dict[str, Any]) -> dict[str, Any]:
    """The paper's qualitative findings, checked on F-measure at every X.

    - uncertain: F(multiple) > F(single) > F(naive) at every X;
    - precise: |F(single) - F(multiple)| <= SIMILAR_F and both > F(naive) at every X;
    - multiple insensitive to X: max - min of its F over X <= SIMILAR_F (in each scenario).
    """
    out: dict[str, Any] = {"similar_f": SIMILAR_F}
    for sc, entry in scenarios.items():
        f = {m: entry["methods"][m][_F] for m in entry["methods"]}
        if not {"naive", "single", "multiple"} <= set(f):
            continue  # the paper's findings compare its three methods
        xs = list(f["multiple"])
        order_at = {x: f["multiple"][x] > f["single"][x] > f["naive"][x] for x in xs}
        similar_at = {x: abs(f["single"][x] - f["multiple"][x]) <= SIMILAR_F
                      and min(f["single"][x], f["multiple"][x]) > f["naive"][x] for x in xs}
        order_ok = all(order_at.values())
        spread = max(f["multiple"].values()) - min(f["multiple"].values())
        res: dict[str, Any] = {
            "multiple_gt_single_gt_naive": order_ok,
            "multiple_gt_single_gt_naive_at": order_at,
            "single_about_multiple_gt_naive": all(similar_at.values()),
            "single_about_multiple_gt_naive_at": similar_at,
            "multiple_f_spread_over_x": round(spread, 4),
            "multiple_insensitive_to_x": spread <= SIMILAR_F,
        }
        main_finding = order_ok if sc == Scenario.UNCERTAIN else res["single_about_multiple_gt_naive"]
        res["paper_finding_holds"] = main_finding and res["multiple_insensitive_to_x"]
        out[sc] = res
    return out


def table_markdown(methods_entry: dict[str, Any], paper: dict[str, Any] | None,
                   top_x: tuple[int, ...] = Config().top_x) -> str:
    """One scenario's table in the paper's layout (P, R, F at each X of ``top_x``), each method's
    paper row beside it (blank at an X the paper does not report)."""
    rows: list[tuple[str, dict[str, Any]]] = []
    for m, e in methods_entry.items():
        rows.append((m, e))
        if paper and m in paper:
            rows.append((f"{m} (paper)", paper[m]))
    return prf_table(rows, top_x).rstrip("\n")


def _pair_table(manifest: dict[str, Any]) -> str:
    rows = manifest.get("session_pairs") or []
    if not rows:
        return ""
    lines = ["| query | reference | tasks | mean query length (m) | mean reference length (m) | mean view overlap (m) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['query']} | {r['reference']} | {r['tasks']} | {r.get('mean_query_length_m', '')} | "
                     f"{r.get('mean_reference_length_m', '')} | {r['mean_view_overlap_m']} |")
    return "\n".join(lines)


def _session_table(manifest: dict[str, Any]) -> str:
    rows = manifest.get("sessions") or []
    if not rows:
        return ""
    lines = ["| session | poses after down-sampling | length (m) | candidate loop-less maps |", "|---|---|---|---|"]
    for s in rows:
        lines.append(f"| {s['name']} | {s['poses']} | {s['length_m']:.0f} | {s.get('candidate_maps', '')} |")
    return "\n".join(lines)


def write_report(bench_dir: str | Path, figures: bool = True) -> dict[str, Any]:
    """Aggregate the task results of ``bench_dir`` into ``results.json``, ``report.md`` and figures."""
    bench = Path(bench_dir)
    manifest, results = load_results(bench)
    scenarios = aggregate(results)
    checks = findings(scenarios)
    pairs = sorted({task_pair_id(r["task"]) for r in results})
    payload = {
        "seed": manifest.get("seed"),
        "config": manifest.get("config"),
        "data": manifest.get("data"),
        "build": manifest.get("build"),
        "tasks": len(pairs),
        "task_runs": len(results),
        "scenarios": scenarios,
        "findings": checks,
        "paper": {"citation": PAPER_CITATION, "scenarios": PAPER_RESULTS},
    }
    figure_names: dict[str, str] = {}
    if figures:
        figure_names = _write_figures(bench, manifest, results, tuple(scenarios))
        payload["figures"] = figure_names
    write_json(bench / "results.json", payload)
    write_text(bench / "report.md", report_markdown(manifest, payload, figure_names))
    return payload


FIGURE_INPUTS = "figures/inputs.json"
"""Per figure of the report, a digest of what it is drawn from (and the pages it was drawn on):
a figure whose digest is unchanged and whose files exist is not drawn again, so resuming a
finished run costs no plotting (issue 25: the gallery was 26 s of an 89 s run)."""


def _digest(*parts: Any) -> str:
    digest = hashlib.sha256()
    for part in parts:
        digest.update(json.dumps(part, sort_keys=True, default=str).encode())
        digest.update(b"\0")
    return digest.hexdigest()


def _file_state(path: Path) -> list[Any]:
    """What identifies a file's content cheaply: its name, size and modification time."""
    try:
        st = path.stat()
    except OSError:
        return [str(path), None]
    return [str(path), st.st_size, st.st_mtime_ns]


def _write_figures(bench: Path, manifest: dict[str, Any], results: list[dict[str, Any]],
                   scenarios: tuple[str, ...]) -> dict[str, str]:
    """Draw the report's figures whose inputs changed since they were drawn (:data:`FIGURE_INPUTS`);
    returns figure key -> file name relative to ``bench``."""
    import importlib.util

    code = hashlib.sha256()  # the drawing code is an input too: the gallery draws with matching's panels
    for module in ("deformap.plotting.bench", "deformap.plotting.matching"):
        spec = importlib.util.find_spec(module)
        code.update(Path(spec.origin).read_bytes() if spec is not None and spec.origin else module.encode())
    code_digest = code.hexdigest()
    try:
        drawn = json.loads((bench / FIGURE_INPUTS).read_text())
    except (OSError, ValueError):
        drawn = {}
    if not isinstance(drawn, dict):
        drawn = {}
    record: dict[str, Any] = {}

    def current(key: str, digest: str) -> list[str] | None:
        """The pages of ``key`` drawn from ``digest`` when all of them still exist, else None."""
        entry = drawn.get(key)
        if not isinstance(entry, dict) or entry.get("inputs") != digest:
            return None
        pages = entry.get("files")
        if not isinstance(pages, list) or not pages or not all((bench / str(p)).is_file() for p in pages):
            return None
        return [str(p) for p in pages]

    def files(chosen: list[dict[str, Any]]) -> list[list[Any]]:
        # The task files the results were read from stand for the results: their states are
        # cheap to digest, the results (with merged poses, ~0.5 MB each) are not.
        return [_file_state(task_file(bench, r["task"]["id"])) for r in chosen]

    methods = result_methods(results)
    names: dict[str, str] = {}
    for sc in scenarios:
        name = f"figures/per_task_f1_{sc}.png"
        chosen = [r for r in results if r["task"]["scenario"] == sc]
        digest = _digest(code_digest, sc, methods, files(chosen))
        if current(f"per_task_{sc}", digest) is None:
            from deformap.plotting.bench import plot_per_task_f1

            plot_per_task_f1(chosen, sc, bench / name, methods)
        record[f"per_task_{sc}"] = {"inputs": digest, "files": [name]}
        names[f"per_task_{sc}"] = name
    # The gallery is picked from these (pick_gallery), so they and their maps are its inputs.
    candidates = [r for r in results if r["task"]["scenario"] == Scenario.UNCERTAIN] or results
    maps = sorted({tuple(_file_state(bench / r["task"][side])) for r in candidates for side in ("query", "reference")},
                  key=str)
    digest = _digest(code_digest, methods, manifest.get("seed"), files(candidates), maps)
    pages = current("gallery", digest)
    if pages is None:
        from deformap.plotting.bench import pick_gallery, plot_gallery

        gallery = pick_gallery(candidates)
        written = plot_gallery(gallery, [_ground_truth_view(bench, r) for r in gallery],
                               bench / "figures" / "gallery.png", methods, seed=manifest.get("seed"))
        pages = [f"figures/{page.name}" for page in written]
    record["gallery"] = {"inputs": digest, "files": pages}
    names["gallery"] = pages[0]
    for k, page in enumerate(pages[1:], start=2):
        names[f"gallery_{k}"] = page
    if record != drawn:
        write_json(bench / FIGURE_INPUTS, record)
    return names


def _ground_truth_view(bench: Path, result: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A task's ground truth as the gallery draws it: both maps' ground-truth poses seen from the
    reference's first pose (the frame the hypotheses are in) and the ground-truth correspondences."""
    from deformap.geometry import se2
    from deformap.evaluation import ground_truth_correspondences
    from deformap.io.map import read_map

    query = read_map(bench / result["task"]["query"])
    reference = read_map(bench / result["task"]["reference"])
    radius = float(result["config"]["match_radius_m"])
    gt_corr = ground_truth_correspondences(query.ground_truth, reference.ground_truth, radius)
    to_ref = se2.inverse(reference.ground_truth[0])
    return se2.compose(to_ref, query.ground_truth), se2.compose(to_ref, reference.ground_truth), gt_corr


def _where(at: dict[str, bool]) -> str:
    """" (holds at X = 1, 2; not at X = 5, 10)" for a per-X check, empty when all agree."""
    yes = [x for x, ok in at.items() if ok]
    no = [x for x, ok in at.items() if not ok]
    if not yes or not no:
        return ""
    return f" (holds at X = {', '.join(yes)}; not at X = {', '.join(no)})"


def report_markdown(manifest: dict[str, Any], payload: dict[str, Any], figure_names: dict[str, str]) -> str:
    """The report text (markdown)."""
    title = {"uncertain": 'Table C: "uncertain map" scenario (both maps from noisy odometry)',
             "precise": 'Table D: "precise map" scenario (reference from ground truth)'}
    out = [f"# Benchmark report: {payload['data']}", "",
           f"{payload['tasks']} tasks (query/reference pairs), each in {len(payload['scenarios'])} scenario(s); "
           f"seed {payload['seed']}. Mean over tasks of precision (P), recall (R) and F-measure (F) over the "
           "top-X ranked hypotheses (docs/design.md, 'Evaluation'). Rows marked (paper) are the paper's own numbers on its "
           f"NCLT benchmark: {PAPER_CITATION}; they are a different data set, shown for the pattern, not as a target "
           "of equality.", ""]
    for sc, entry in payload["scenarios"].items():
        top_x = Config.from_dict(payload.get("config") or {}).top_x
        out += [f"## {title.get(sc, sc)}", "", table_markdown(entry["methods"], PAPER_RESULTS.get(sc), top_x), ""]
        f = payload["findings"].get(sc, {})
        if sc == Scenario.UNCERTAIN:
            out.append(f"- multiple > single > naive (F at every X): **{'holds' if f.get('multiple_gt_single_gt_naive') else 'does not hold'}**"
                       + _where(f.get("multiple_gt_single_gt_naive_at", {})))
        else:
            out.append(f"- single ≈ multiple (|ΔF| ≤ {SIMILAR_F}) > naive (F at every X): "
                       f"**{'holds' if f.get('single_about_multiple_gt_naive') else 'does not hold'}**"
                       + _where(f.get("single_about_multiple_gt_naive_at", {})))
        out.append(f"- multiple insensitive to X (F spread {f.get('multiple_f_spread_over_x')} ≤ {SIMILAR_F}): "
                   f"**{'holds' if f.get('multiple_insensitive_to_x') else 'does not hold'}**")
        out.append("")
        if entry.get("diagnostics"):
            out += [f"### Where accuracy is lost ({sc})", "",
                    "From ground truth, never seen by a method (docs/baselines.md defines each figure): oracle F = "
                    "the best F among all of a method's hypotheses; loss = its 1 - F@1 attributed to retrieval "
                    "(no true seed or fewer than 5 true pairs in C), generation (oracle below 0.9), ranking "
                    "(oracle above F@1 by more than 0.1) or other.", "", diagnostics_markdown(entry["diagnostics"]),
                    own_ceilings_markdown(entry["diagnostics"])]
        if f"per_task_{sc}" in figure_names:
            out += [f"![per-task F@1, {sc}]({figure_names[f'per_task_{sc}']})", ""]
    if "gallery" in figure_names:
        methods = list(next(iter(payload["scenarios"].values()))["methods"]) if payload["scenarios"] else []
        out += ["## Example tasks (the paper's Fig. B layout)", "",
                f"One task per session pair, one row each: the top hypothesis of {', '.join(methods)}, then the "
                "ground truth; axes in metres, query orange, reference red, every 10th correspondence blue, the seed "
                "constraint a large circle and constraints added by deformation small circles.", "",
                f"![gallery]({figure_names['gallery']})", ""]
        k = 2
        while f"gallery_{k}" in figure_names:
            out += [f"![gallery, page {k}]({figure_names[f'gallery_{k}']})", ""]
            k += 1
    sessions = _session_table(manifest)
    if sessions:
        out += ["## Sessions", "", sessions, ""]
    pairs = _pair_table(manifest)
    if pairs:
        out += ["## Tasks per session pair", "", pairs, ""]
    if manifest.get("covisibility_rule"):
        out += [f"Image correspondence while building: {manifest['covisibility_rule']}.", ""]
    return "\n".join(out)
