"""``deformap world``: build the synthetic campus and write its four sessions' map files."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("world")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for one map file per session (<name>.npz) and world.json.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True,
              help="Seed of everything random in the world (roads, routes, odometry noise, appearance).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write a figure (.png, .pdf or .svg) of the road network and the ground-truth routes (metres).")
@click.option("--descriptor-dim", type=click.IntRange(min=1), default=4096, show_default=True,
              help="Length of each simulated image descriptor (number of units, like AlexNet fc6).")
@click.option("--sessions", "n_sessions", type=click.IntRange(min=4), default=4, show_default=True,
              help="Number of sessions: the four built-in ones, then shorter extra sessions s04, s05, ... "
                   "(600-1,400 m each, from random intersections, seasons 4, 5, ...); the four stay identical.")
def world_command(out_dir: Path, seed: int, plot_path: Path | None, descriptor_dim: int, n_sessions: int) -> None:
    """Build the synthetic campus (about 1 km x 1 km, four seasonal sessions "01", "03", "08",
    "11" of about 2.5 km at 1 m pose spacing, plus any extra sessions) and write its maps.

    Each session's map holds dead-reckoned poses from noisy odometry (own frame), the odometry
    and its covariance, simulated descriptors, timestamps and the ground-truth route (world
    frame, metres). world.json records the seed, every parameter and, per session, its poses,
    length (m) and end-point drift (m).
    """
    import dataclasses
    import time

    from rich.table import Table

    from deformap.cli.common import check_output_folder, check_plot_file, console
    from deformap.synthetic.routes import ExtraRouteParams
    from deformap.synthetic.world import WorldConfig, build_world, write_world

    check_output_folder(out_dir, "--out")
    check_plot_file(plot_path, "--plot")
    defaults = WorldConfig()
    config = defaults.replace(appearance=dataclasses.replace(defaults.appearance, descriptor_dim=descriptor_dim),
                              extra_routes=ExtraRouteParams(count=n_sessions - len(defaults.routes.names)))
    start = time.perf_counter()
    world = build_world(config, seed)
    built = time.perf_counter() - start
    payload = write_world(world, out_dir)
    if plot_path is not None:
        from deformap.plotting.world import plot_world

        plot_world(world, plot_path)

    table = Table(title=f"synthetic world, seed {seed} ({built:.1f} s to build)")
    table.add_column("session")
    table.add_column("season", justify="right")
    table.add_column("poses", justify="right")
    table.add_column("length (m)", justify="right")
    table.add_column("drift (m)", justify="right")
    for entry in payload["sessions"]:
        table.add_row(entry["name"], str(entry["season"]), str(entry["poses"]), f"{entry['length_m']:.1f}",
                      f"{entry['drift_m']:.1f}")
    console.print(table)
    console.print(f"wrote {len(payload['sessions'])} maps and world.json to {out_dir}"
                  + (f", figure {plot_path}" if plot_path is not None else ""))


def register(cli: click.Group) -> None:
    """Add the ``world`` command to the ``deformap`` group."""
    cli.add_command(world_command)
