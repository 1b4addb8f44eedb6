"""``deformap demo [--tasks N] [--seed S] [--out DIR]``: every registered method on the synthetic campus."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import ProgressDisplay, check_output_folder, config_option, console, load_config


def register(cli: click.Group) -> None:
    @cli.command("demo")
    @click.option("--tasks", "n_tasks", type=click.IntRange(min=1), default=10, show_default=True,
                  help="Query/reference tasks to draw.")
    @click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Seeds the world and the task draw.")
    @click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("out/demo"),
                  show_default=True, help="Folder for results.json, table.md and the figures.")
    @config_option
    def demo_command(n_tasks: int, seed: int, out_dir: Path, config_file: Path | None) -> None:
        """Build the synthetic campus, draw tasks, compare every registered method (see `deformap match --help`)."""
        import time

        import numpy as np
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

        from deformap.atomic import write_json, write_text
        from deformap.demo import run_demo, select_tasks
        from deformap.experiment.summary import prf_table
        from deformap.plotting.matching import plot_match
        from deformap.synthetic.world import build_world

        check_output_folder(out_dir, "--out")
        config = load_config(config_file)
        start = time.perf_counter()
        with console.status("building the synthetic campus"):
            world = build_world(seed=seed)  # the built-in campus (its own WorldConfig)
        console.print(f"world: {len(world.sessions)} sessions in {time.perf_counter() - start:.1f} s")
        tasks = select_tasks(world.sessions, n_tasks, seed, config)
        if len(tasks) < n_tasks:
            console.print(f"only {len(tasks)} tasks with enough view overlap could be drawn")
        out_dir.mkdir(parents=True, exist_ok=True)
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with ProgressDisplay(*columns, console=console, transient=False) as progress:
            bar = progress.add_task("tasks", total=len(tasks))

            def on_task(task, result) -> None:  # noqa: ANN001
                if task.id == 0:
                    for name, entry in result["methods"].items():
                        top = entry.get("top")
                        if top is not None:
                            plot_match(out_dir / f"first_task_{name}.png", task.query, task.reference,
                                       np.asarray(top["merged_query"]), np.asarray(top["merged_reference"]),
                                       np.asarray(top["constraints"], dtype=np.int64).reshape(-1, 2),
                                       f"{name}: best of task 0 (score {top['score']:g})", config.match_radius_m)
                progress.advance(bar)

            results = run_demo(tasks, config, on_task)
        results["seconds_total"] = round(time.perf_counter() - start, 2)
        results["config"] = config.to_dict()
        results["seed"] = seed
        write_json(out_dir / "results.json", results)
        markdown = prf_table(list(results["methods"].items()), config.top_x)
        write_text(out_dir / "table.md", f"Demo: {len(tasks)} tasks, seed {seed} (`deformap demo --tasks {n_tasks} "
                   f"--seed {seed}`)\n\n" + markdown)
        # 15 columns do not fit 80 characters: print the table at its natural width.
        from rich.console import Console

        Console(stderr=True, highlight=False, width=max(console.width, 160), markup=False).print(
            f"{len(tasks)} tasks: mean precision / recall / F over the top-X hypotheses\n" + markdown)
        console.print(f"total {results['seconds_total']:.1f} s -> {out_dir}")
