"""``deformap merge``: many sessions into one map, pair jobs on a process pool or a Dask cluster."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from deformap.cli.common import config_option, console, load_config


@click.command("merge")
@click.argument("maps", nargs=-1, required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for pairs/, merge.json, merged.npz, merged.g2o, trajectories/ and the figures.")
@click.option("--method", default=None,
              help="Matching method of every pair (a registered method; default: deformap match's default, robust).")
@click.option("--scheduler", default="processes", show_default=True,
              help="Where the pair jobs run: 'processes' (a local process pool), 'local' (a Dask LocalCluster "
                   "of --workers processes) or the address of a running Dask scheduler (tcp://host:8786).")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Worker processes for 'processes' and 'local' (default: the machine's cores).")
@click.option("--resume", is_flag=True,
              help="Keep pair files of an earlier run with the same maps, method and config; compute only the rest.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Recorded in merge.json (the merge itself draws no random numbers).")
@click.option("--no-plots", is_flag=True, help="Skip the two figures.")
@click.option("--all-pairs", is_flag=True,
              help="Match every ordered pair of sessions (N squared jobs) instead of the pairs the fleet index selects.")
@config_option
def merge_command(maps: tuple[Path, ...], out_dir: Path, method: str | None, scheduler: str, workers: int | None,
                  resume: bool, seed: int, no_plots: bool, all_pairs: bool, config_file: Path | None) -> None:
    """Merge the sessions MAP... into one map: match the pairs of sessions the fleet index selects
    (both directions; every ordered pair with --all-pairs) and each session with itself with the
    matcher (deformap match) and accept the pairs its verdict says match, solve one joint pose graph of all sessions with GNC (the
    first session's frame is the common frame), and drop the links the solved map disagrees with.

    Writes DIR/pairs/<query>__<reference>.json as each pair finishes, then DIR/merge.json,
    DIR/merged.npz, DIR/trajectories/<name>.tum, DIR/merged.g2o, DIR/merged.png and
    DIR/session_graph.png. ATE (m) before and after the merge is reported where the maps have
    ground truth.
    """
    import logging
    import os
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
    from rich.table import Table

    from deformap.cli.common import check_output_folder
    from deformap.multisession.run import default_config, merge
    from deformap.scheduling import check_reachable, check_scheduler

    check_output_folder(out_dir, "--out")
    check_scheduler(scheduler)
    check_reachable(scheduler)  # before any work: one line, not the Dask client's wait
    # Dask's own logging (workers lost, connections closed on Ctrl-C) is not for this terminal:
    # errors only, here and in the worker processes a LocalCluster starts (they read the environment).
    os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error")
    logging.getLogger("distributed").setLevel(logging.ERROR)

    # Without --config: the matcher's defaults.
    config = default_config() if config_file is None else load_config(config_file)
    started = time.perf_counter()
    state: dict[str, Any] = {"n": 0}
    with Progress(TextColumn("[bold]merge"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=console, transient=True) as progress:
        def note(message: str) -> None:
            progress.console.print(f"[{time.perf_counter() - started:6.0f} s] {message}")

        def on_start(todo: int, kept: int) -> None:
            state["total"] = todo
            state["bar"] = progress.add_task("pairs", total=todo)
            note(f"{todo} pair job(s) to compute, {kept} kept from an earlier run")

        def on_done(result: dict[str, Any]) -> None:
            state["n"] += 1
            progress.advance(state["bar"])
            verdict = "accepted" if result["accepted"] else "rejected"
            confidence = result.get("confidence")
            sure = "" if confidence is None else f", confidence {confidence:.2f}"
            progress.console.print(f"[{state['n']}/{state['total']}] {result['query']}->{result['reference']}: "
                                   f"{verdict} ({result['consistent_loops']} loops{sure}, {result['seconds']:.1f} s)")

        summary = merge(list(maps), out_dir, method=method, config=config, scheduler=scheduler, workers=workers,
                        resume=resume, seed=seed, plots=not no_plots, all_pairs=all_pairs, on_start=on_start,
                        on_done=on_done, on_note=note)
    payload = summary.payload
    table = Table(title=f"merge of {len(payload['sessions'])} sessions ({payload['method']}, "
                        f"{len(payload['accepted_pairs'])} of {len(payload['pairs'])} pairs accepted)")
    table.add_column("session")
    table.add_column("poses", justify="right")
    table.add_column("component", justify="right")
    ate = payload["ate_m"]
    columns = (("dead_reckoning", "ATE dead reckoning (m)"), ("after", "after, alone (m)"),
               ("after_component", "after, component (m)"), ("ceiling", "ceiling, alone (m)"))
    if ate is not None:
        for _, title in columns:
            table.add_column(title, justify="right")
    for s_ in payload["sessions"]:
        row = [s_["name"], str(s_["poses"]), str(s_["component"])]
        if ate is not None:
            row += [f"{ate[s_['name']][key]:.1f}" for key, _ in columns]
        table.add_row(*row)
    console.print(table)
    nw = payload["joint"]["never_worse"]
    console.print(f"joint graph: {payload['joint']['inliers']} of {payload['joint']['loops']} loops kept by GNC "
                  f"({payload['joint']['seconds']:.1f} s); never worse: {len(nw['dropped_links'])} link(s) dropped; "
                  f"{payload['pairs_computed']} pair(s) computed, {payload['pairs_kept']} kept "
                  f"(of {payload['pair_jobs_all']} with --all-pairs); {payload['seconds']:.1f} s in all")
    console.print(f"wrote {out_dir / 'merge.json'}, merged.npz, merged.g2o, trajectories/ (TUM, KITTI)"
                  + ("" if no_plots else ", merged.png, session_graph.png"))


def register(cli: click.Group) -> None:
    """Add the ``merge`` command to the ``deformap`` group."""
    cli.add_command(merge_command)
