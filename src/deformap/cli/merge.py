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
              help="Matching method of every pair (a registered method; default: the merge's default, docs/merge.md).")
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
@config_option
def merge_command(maps: tuple[Path, ...], out_dir: Path, method: str | None, scheduler: str, workers: int | None,
                  resume: bool, seed: int, no_plots: bool, config_file: Path | None) -> None:
    """Merge the sessions MAP... into one map: match every ordered pair of sessions and each
    session with itself, accept or reject each pair's best hypothesis, and solve one joint pose
    graph of all sessions with GNC (the first session's frame is the common frame).

    Writes DIR/pairs/<query>__<reference>.json as each pair finishes, then DIR/merge.json,
    DIR/merged.npz, DIR/trajectories/<name>.tum, DIR/merged.g2o, DIR/merged.png and
    DIR/session_graph.png. ATE (m) before and after the merge is reported where the maps have
    ground truth.
    """
    from rich.table import Table

    from deformap.cli.common import check_output_folder
    from deformap.multisession.run import merge
    from deformap.scheduling import check_reachable, check_scheduler

    check_output_folder(out_dir, "--out")
    check_scheduler(scheduler)
    check_reachable(scheduler)  # before any work: one line, not the Dask client's wait
    from deformap.multisession.run import default_config

    # Without --config: the defaults with exact retrieval (docs/merge.md says why).
    config = default_config() if config_file is None else load_config(config_file)
    done = {"n": 0, "total": 0}

    def started(todo: int, kept: int) -> None:
        done["total"] = todo
        console.print(f"{todo} pair(s) to compute, {kept} kept from an earlier run")

    def finished(result: dict[str, Any]) -> None:
        done["n"] += 1
        verdict = "accepted" if result["accepted"] else "rejected"
        console.print(f"[{done['n']}/{done['total']}] {result['query']}->{result['reference']}: {verdict} "
                      f"({result['consistent_loops']} loops, {result['seconds']:.1f} s)")

    summary = merge(list(maps), out_dir, method=method, config=config, scheduler=scheduler, workers=workers,
                    resume=resume, seed=seed, plots=not no_plots, on_start=started, on_done=finished,
                    on_note=lambda msg: console.print(msg))
    payload = summary.payload
    table = Table(title=f"merge of {len(payload['sessions'])} sessions ({payload['method']}, "
                        f"{len(payload['accepted_pairs'])} of {len(payload['pairs'])} pairs accepted)")
    table.add_column("session")
    table.add_column("poses", justify="right")
    table.add_column("component", justify="right")
    ate = payload["ate_m"]
    if ate is not None:
        table.add_column("ATE before (m)", justify="right")
        table.add_column("ATE after (m)", justify="right")
    for s in payload["sessions"]:
        row = [s["name"], str(s["poses"]), str(s["component"])]
        if ate is not None:
            row += [f"{ate[s['name']]['before']:.1f}", f"{ate[s['name']]['after']:.1f}"]
        table.add_row(*row)
    console.print(table)
    console.print(f"joint graph: {payload['joint']['inliers']} of {payload['joint']['loops']} loops kept by GNC "
                  f"({payload['joint']['seconds']:.1f} s); {payload['pairs_computed']} pair(s) computed, "
                  f"{payload['pairs_kept']} kept; {payload['seconds']:.1f} s in all")
    console.print(f"wrote {out_dir / 'merge.json'}, merged.npz, merged.g2o, trajectories/ (TUM, KITTI)"
                  + ("" if no_plots else ", merged.png, session_graph.png"))


def register(cli: click.Group) -> None:
    """Add the ``merge`` command to the ``deformap`` group."""
    cli.add_command(merge_command)
