"""``deformap bench --build DIR --data sessions`` and ``--run DIR`` on a whole-session benchmark:
the thin command-line side of :mod:`deformap.experiment.whole_sessions`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from deformap.cli.common import console, load_config


def build_sessions(out: Path, seed: int, sessions: int, config_file: Path | None) -> None:
    """Build the whole-session benchmark into ``out`` and print its pairs by street sharing."""
    from collections import Counter

    from rich.table import Table

    from deformap.experiment.whole_sessions import SessionBenchParams, build_sessions_benchmark

    config = load_config(config_file)
    params = SessionBenchParams(sessions=sessions)
    with console.status(f"building the whole-session benchmark in {out} ..."):
        manifest = build_sessions_benchmark(out, config, params, seed, on_note=console.print)
    t = Table(title=f"sessions (seed {seed})")
    for col in ("session", "group", "poses", "length (m)"):
        t.add_column(col)
    for s in manifest["sessions"]:
        t.add_row(s["name"], s["group"], str(s["poses"]), f"{s['length_m']:.0f}")
    console.print(t)
    kinds = Counter(p["street"] for p in manifest["pairs"])
    console.print(f"{len(manifest['pairs'])} ordered pairs (" + ", ".join(f"{n} {k}" for k, n in sorted(kinds.items()))
                  + f") written to {out / 'manifest.json'}")


def run_sessions(bench_dir: Path, jobs: int | None, resume: bool, methods: tuple[str, ...] | None) -> None:
    """Run every pair with every method (or ``methods``), then write and print the summary."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from deformap.experiment.whole_sessions import run_sessions_benchmark, write_sessions_report

    state: dict[str, Any] = {}
    with Progress(TextColumn("[bold]bench sessions"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console) as progress:
        def on_start(todo: int, kept: int) -> None:
            state["bar"] = progress.add_task("pairs", total=todo)
            if kept:
                progress.console.print(f"resuming: {kept} finished pair(s) kept, {todo} to compute")

        done = run_sessions_benchmark(bench_dir, jobs=jobs, resume=resume, methods=methods, on_start=on_start,
                                      on_done=lambda _id: progress.advance(state["bar"]))
    payload = write_sessions_report(bench_dir)
    t = Table(title=f"whole sessions, {payload['pairs']} pairs (seed {payload['seed']})")
    for col in ("method", "mean F@1 sharing", "F@1 ceiling", "wrong", "missed", "no street: no match", "seed recall",
                "ATE dead reck. / after / ceiling (m)", "median s"):
        t.add_column(col)
    for m, s in payload["methods"].items():
        def f(v: Any, spec: str = ".2f") -> str:
            return "-" if v is None else format(v, spec)

        t.add_row(m, f(s["mean_f_at_1_shared"], ".3f"), f(s.get("mean_f_at_1_ceiling_shared"), ".3f"),
                  str(s["wrong_matches"]), str(s["missed_matches"]),
                  f"{s['no_street_said_no_match']} of {s['pairs_sharing_no_street']}", f(s["seed_recall_shared"]),
                  f"{f(s['mean_ate_dead_reckoning_m'], '.1f')} / {f(s['mean_ate_after_m'], '.1f')} / "
                  f"{f(s['mean_ate_ceiling_m'], '.1f')}", f(s["median_seconds"], ".1f"))
    console.print(t)
    console.print(f"computed {len(done['computed'])} pair(s), kept {len(done['kept'])}; wrote "
                  f"{bench_dir / 'report.md'} and {bench_dir / 'results.json'}")
