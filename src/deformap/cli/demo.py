"""``deformap demo [--tasks N] [--seed S] [--out DIR]``: every registered method on the synthetic campus."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import check_output_folder, config_option, console, load_config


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

        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
        from rich.table import Table

        from deformap.atomic import write_json, write_text
        from deformap.demo import results_table, run_demo, select_tasks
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
        with Progress(*columns, console=console, transient=False) as progress:
            bar = progress.add_task("tasks", total=len(tasks))

            def on_task(outcome) -> None:
                if outcome.task.id == 0:
                    for name, ranked in outcome.ranked.items():
                        if len(ranked):
                            best = ranked[0]
                            plot_match(out_dir / f"first_task_{name}.png", outcome.task.query, outcome.task.reference,
                                       best.merged_query, best.merged_reference, best.constraints,
                                       f"{name}: best of task 0 (score {best.score})", config.match_radius_m)
                progress.advance(bar)

            results = run_demo(tasks, config, on_task)
        results["seconds_total"] = round(time.perf_counter() - start, 2)
        results["config"] = config.to_dict()
        results["seed"] = seed
        write_json(out_dir / "results.json", results)
        markdown = results_table(results["methods"], config.top_x)
        write_text(out_dir / "table.md", f"Demo: {len(tasks)} tasks, seed {seed} (`deformap demo --tasks {n_tasks} "
                   f"--seed {seed}`)\n\n" + markdown)
        table = Table(title=f"{len(tasks)} tasks: mean precision / recall / F over the top-X hypotheses")
        xs = [str(x) for x in config.top_x]
        table.add_column("method")
        for key in ("P", "R", "F"):
            for x in xs:
                table.add_column(f"{key}@{x}", justify="right")
        table.add_column("hyp/task", justify="right")
        table.add_column("s/task", justify="right")
        for name, r in results["methods"].items():
            table.add_row(name, *[f"{r[k][x]:.2f}" for k in ("precision", "recall", "f_measure") for x in xs],
                          f"{r['hypotheses_per_task']:.0f}", f"{r['seconds_per_task']:.2f}")
        # 15 columns do not fit 80 characters: print the table at its natural width.
        from rich.console import Console

        Console(stderr=True, highlight=False, width=max(console.width, 160)).print(table)
        console.print(f"total {results['seconds_total']:.1f} s -> {out_dir}")
