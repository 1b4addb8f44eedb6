"""``deformap bench``: build the paper's benchmark, run every method on it, write the report."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from deformap.cli.common import ProgressDisplay, config_option, console, data_source_option, load_config


@click.command(name="bench")
@click.option("--build", "build_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Build a benchmark into DIR (task maps + DIR/manifest.json).")
@click.option("--run", "run_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Run every task of the benchmark in DIR; writes DIR/tasks/, DIR/results.json, DIR/report.md.")
@click.option("--report", "report_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Only (re)write the report of a finished run in DIR.")
@data_source_option(default="synthetic", lead="Where the sessions come from (with --build): ")
@click.option("--data-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="The data source's own folder (default: its folder inside $DEFORMAP_DATA_DIR, else, in a "
                   "source checkout, inside ../shared/data).")
@click.option("--descriptors", "descriptor_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="nclt: folder of <date>.npz descriptor files (from `deformap features`) instead of simulated appearance.")
@click.option("--pairs", type=int, default=10, show_default=True, help="Tasks kept per ordered session pair.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the world, appearance and odometry noise.")
@click.option("--sessions", "n_sessions", type=int, default=4, show_default=True,
              help="With --data sessions: sessions of the synthetic world (the four built-in ones, then shorter "
                   "extra ones s04, s05, ...); every ordered pair of them is matched whole.")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Worker processes for --run, at least 1 (default: the machine's cores).")
@click.option("--resume", is_flag=True,
              help="With --run: keep finished task results and compute only what they lack (methods "
                   "missing from a task's result are added to it, the others' entries kept).")
@click.option("--methods", "methods", type=str, default=None,
              help="With --run: comma-separated registered methods to run (default: every registered method).")
@click.option("--scheduler", default="processes", show_default=True,
              help="With --run: 'processes' (a local process pool of --jobs workers), 'local' (a Dask LocalCluster "
                   "of --jobs worker processes) or the address of a running Dask scheduler (tcp://host:8786).")
@config_option
def bench(build_dir: Path | None, run_dir: Path | None, report_dir: Path | None, data: str, data_dir: Path | None,
          descriptor_dir: Path | None, pairs: int, seed: int, n_sessions: int, jobs: int | None, resume: bool,
          methods: str | None, scheduler: str, config_file: Path | None) -> None:
    """Build (--build DIR) or run (--run DIR) the paper's map-matching benchmark.

    --build cuts loop-less maps from the sessions, keeps the pairs with the largest view overlap
    and saves them in two scenarios (uncertain, precise); --run matches every task with every
    registered method (see `deformap match --help`) and writes per-task results as they finish,
    then the report.
    """
    from deformap.errors import InputError

    from deformap.scheduling import check_reachable, check_scheduler

    check_scheduler(scheduler)
    check_reachable(scheduler)  # before any work: one line, not the Dask client's wait
    _check_one_step(click.get_current_context(), build_dir, run_dir, report_dir)
    from deformap.experiment import whole_sessions

    if build_dir is not None and data == whole_sessions.DATA:
        from deformap.cli.bench_sessions import build_sessions

        for given, option in ((data_dir, "--data-dir"), (descriptor_dir, "--descriptors")):
            if given is not None:
                raise InputError(f"bench: {option} has no effect with --data sessions (its real-geometry data is "
                                 "found in $DEFORMAP_DATA_DIR or the checkout's data folder)")
        build_sessions(build_dir, seed, n_sessions, config_file)
    elif build_dir is not None:
        if click.get_current_context().get_parameter_source("n_sessions").name != "DEFAULT":
            raise InputError("bench: --sessions belongs to --data sessions")
        _build(build_dir, data, data_dir, descriptor_dir, pairs, seed, config_file)
    if run_dir is not None and whole_sessions.is_sessions_benchmark(run_dir):
        from deformap.cli.bench_sessions import run_sessions

        if scheduler != "processes":
            raise InputError("bench: a whole-session benchmark runs on the local process pool (--scheduler processes)")
        run_sessions(run_dir, jobs, resume, _method_list(methods))
    elif run_dir is not None:
        _run(run_dir, jobs, resume, scheduler, _method_list(methods))
    elif report_dir is not None and whole_sessions.is_sessions_benchmark(report_dir):
        whole_sessions.write_sessions_report(report_dir)
        console.print(f"wrote {report_dir / 'report.md'} and {report_dir / 'results.json'}")
    elif report_dir is not None:
        from deformap.experiment.report import write_report

        write_report(report_dir)
        console.print(f"wrote {report_dir / 'report.md'} and {report_dir / 'results.json'}")


_BUILD_ONLY = ("data", "data_dir", "descriptor_dir", "pairs", "seed", "n_sessions", "config_file")
_RUN_ONLY = ("jobs", "resume", "scheduler", "methods")


def _check_one_step(ctx: click.Context, build_dir: Path | None, run_dir: Path | None, report_dir: Path | None) -> None:
    """One step per call, by design: ``--build`` and ``--run`` together (or with ``--report``) are bad
    input, so a mistyped command never starts a whole benchmark run; an option of another step
    (``--seed`` with ``--run``, ``--jobs`` with ``--build``) is bad input instead of being ignored."""
    from click.core import ParameterSource

    from deformap.errors import InputError

    given = [f"--{n} {d}" for n, d in (("build", build_dir), ("run", run_dir), ("report", report_dir)) if d is not None]
    if not given:
        raise InputError("bench: give one of --build DIR, --run DIR or --report DIR")
    if len(given) > 1:
        raise InputError(f"bench: {' and '.join(given)}: one step per call (build, then run: "
                         "`deformap bench --build DIR` and then `deformap bench --run DIR`)")

    def explicit(name: str) -> bool:
        return ctx.get_parameter_source(name) not in (None, ParameterSource.DEFAULT)

    step, wrong = (("--build", _RUN_ONLY) if build_dir is not None else
                   ("--run", _BUILD_ONLY) if run_dir is not None else ("--report", _BUILD_ONLY + _RUN_ONLY))
    for name in wrong:
        if explicit(name):
            option = "--config" if name == "config_file" else "--" + name.replace("_dir", "-dir").replace("_", "-")
            if name == "descriptor_dir":
                option = "--descriptors"
            if name == "n_sessions":
                option = "--sessions"
            raise InputError(f"bench: {option} has no effect with {step} (it belongs to "
                             f"{'--run' if name in _RUN_ONLY else '--build'})")


def _build(out: Path, data: str, data_dir: Path | None, descriptor_dir: Path | None, pairs: int, seed: int,
           config_file: Path | None) -> None:
    from rich.table import Table

    from deformap.experiment.build import BuildParams, build_benchmark

    config = load_config(config_file)
    with console.status(f"building the {data} benchmark in {out} ..."):
        manifest = build_benchmark(out, data=data, config=config, params=BuildParams(pairs=pairs), seed=seed,
                                   data_dir=data_dir, descriptor_dir=descriptor_dir)
    if manifest.get("sessions"):
        t = Table(title="sessions (after down-sampling)")
        for col in ("session", "poses", "length (m)", "candidate maps"):
            t.add_column(col)
        for s in manifest["sessions"]:
            t.add_row(str(s["name"]), str(s["poses"]), f"{s['length_m']:.0f}", str(s.get("candidate_maps", "")))
        console.print(t)
    t = Table(title="tasks per ordered session pair")
    for col in ("query", "reference", "tasks", "mean query m", "mean ref m", "mean overlap m"):
        t.add_column(col)
    for p in manifest.get("session_pairs", []):
        t.add_row(str(p["query"]), str(p["reference"]), str(p["tasks"]), str(p.get("mean_query_length_m", "")),
                  str(p.get("mean_reference_length_m", "")), str(p["mean_view_overlap_m"]))
    console.print(t)
    console.print(f"{len(manifest['tasks'])} task runs written to {out / 'manifest.json'}")


def _method_list(methods: str | None) -> tuple[str, ...] | None:
    """``--methods a,b``: registered names (an unknown one is bad input naming the registered ones)."""
    if methods is None:
        return None
    from deformap.errors import InputError
    from deformap.methods import get_method

    names = tuple(m.strip() for m in methods.split(",") if m.strip())
    if not names:
        raise InputError(f"--methods: expected comma-separated method names, got {methods!r}")
    return tuple(get_method(name).name for name in names)


def _run(bench_dir: Path, jobs: int | None, resume: bool, scheduler: str = "processes",
         methods: tuple[str, ...] | None = None) -> None:
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from deformap.experiment.report import write_report
    from deformap.experiment.run import run_benchmark

    state: dict[str, Any] = {}
    with ProgressDisplay(TextColumn("[bold]bench"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=console) as progress:
        def on_start(todo: int, kept: int) -> None:
            state["bar"] = progress.add_task("tasks", total=todo)
            if kept:
                progress.console.print(f"resuming: {kept} finished task(s) kept, {todo} to compute")

        def run(executor: Any = None) -> Any:
            return run_benchmark(bench_dir, jobs=jobs, resume=resume, on_start=on_start, methods=methods,
                                 on_done=lambda _id: progress.advance(state["bar"]), executor=executor)

        from deformap.scheduling import open_executor

        with open_executor(scheduler, jobs, on_note=progress.console.print) as executor:
            summary = run(executor)
    payload = write_report(bench_dir)
    console.print(f"computed {len(summary.computed)} task(s), kept {len(summary.skipped)}; "
                  f"wrote {bench_dir / 'report.md'} and {bench_dir / 'results.json'}")
    for sc, entry in payload["scenarios"].items():
        f = {m: e["f_measure"]["1"] for m, e in entry["methods"].items()}
        finding = payload["findings"].get(sc, {}).get("paper_finding_holds")  # needs the paper's three
        console.print(f"{sc}: F@1 " + ", ".join(f"{m} {v:.2f}" for m, v in f.items())
                      + ("" if finding is None else f"; paper finding holds: {finding}"))


def register(cli: click.Group) -> None:
    cli.add_command(bench)
