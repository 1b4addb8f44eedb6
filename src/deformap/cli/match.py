"""``deformap match QUERY REF --method M -o OUT [--plot PNG] [--keep-poses N]``: rank hypotheses."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import click

from deformap.cli.common import (ProgressDisplay, check_distinct_paths, check_output_file, check_plot_file,
                                 config_option, console, load_config, load_map_pair, method_option, print_warnings)


def register(cli: click.Group) -> None:
    @cli.command("match")
    @click.argument("query", metavar="QUERY", type=click.Path(dir_okay=False, path_type=Path))
    @click.argument("reference", metavar="REF", type=click.Path(dir_okay=False, path_type=Path))
    @method_option(default="robust")
    @click.option("-o", "--out", "out", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="JSON file of the ranked hypotheses.")
    @click.option("--plot", "plot", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Figure (.png, .pdf or .svg) of the best hypothesis (and the ground truth where the maps have it).")
    @click.option("--keep-poses", type=click.IntRange(min=0), default=10, show_default=True,
                  help="Write merged poses for this many top hypotheses.")
    @click.option("--brute-force", is_flag=True, help="Exhaustive retrieval (the 'exact' front-end) instead of the config's.")
    @click.option("-q", "--quiet", is_flag=True, help="No progress display (retrieval, seeds, solves).")
    @config_option
    def match_command(query: Path, reference: Path, method: str, out: Path, plot: Path | None,
                      keep_poses: int, brute_force: bool, quiet: bool, config_file: Path | None) -> None:
        """Match QUERY against REF (map files) and write the ranked hypotheses to OUT."""
        from deformap.diagnostics import retrieval_warnings
        from deformap.fingerprint import map_fingerprint
        from deformap.io.match import write_match
        from deformap.matching import match, retrieval_summary

        check_output_file(out, "--out")
        check_plot_file(plot, "--plot")
        check_distinct_paths({"QUERY": query, "REF": reference, "--config": config_file},
                             {"--out": out, "--plot": plot})
        config = load_config(config_file)
        q, r = load_map_pair(query, reference)
        if brute_force:  # recorded in the output's config, so the run can be reproduced from it
            config = config.replace(retrieval="exact", robust_retrieval=None)  # every method on exact
        with stage_display(quiet):
            outcome = match(q, r, method, config)
        ranked = outcome.ranked
        print_warnings(retrieval_warnings(outcome.retrieval, config))
        extra = {  # which maps the match was made from: evaluate refuses any others
            "query": {"file": str(query), **map_fingerprint(q)},
            "reference": {"file": str(reference), **map_fingerprint(r)},
            "retrieval": retrieval_summary(outcome.retrieval),
        }
        write_match(out, ranked, config, keep_poses=keep_poses, extra=extra, verdict=outcome.verdict)
        best = ranked[0] if len(ranked) else None
        console.print(
            f"{method}: {plural(len(ranked), 'hypothesis', 'hypotheses')} from "
            f"{len(outcome.retrieval.pairs)} correspondences, "
            f"{plural(ranked.solves, 'solve', 'solves')} in {ranked.solve_seconds:.2f} s"
            + (f"; best score {best.score} with {len(best.constraints)} constraints" if best is not None else "")
            + f" -> {out}"
        )
        if outcome.verdict is not None:
            v = outcome.verdict
            console.print(f"verdict: [bold]{v.verdict}[/bold] (confidence {v.confidence:.2f}): {v.reason}",
                          highlight=False)
        if plot is not None:
            from deformap.plotting.matching import plot_match

            if best is None:
                console.print("no hypothesis: no plot written")
            else:
                plot_match(plot, q, r, best.merged_query, best.merged_reference, best.constraints,
                           f"{method}: best hypothesis (score {best.score})", config.match_radius_m)


def plural(count: int, one: str, many: str) -> str:
    """``"1 hypothesis"``, ``"3 hypotheses"``."""
    return f"{count} {one if count == 1 else many}"


@contextlib.contextmanager
def stage_display(quiet: bool) -> Iterator[None]:
    """Show the match's stages as they happen (retrieval, then seeds, then a running count of
    graph solves, each with its elapsed time) on the terminal; nothing when ``quiet``."""
    if quiet:
        yield
        return
    from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

    from deformap import progress

    labels = {"retrieval": "correspondences", "seeds": "seed alignments", "solves": "graph solves"}
    with ProgressDisplay(SpinnerColumn(finished_text="done"), TextColumn("{task.description}"), TimeElapsedColumn(),
                         console=console, transient=False) as bar:
        tasks = {"retrieval": bar.add_task("retrieval: finding image correspondences", total=None)}
        counts = dict.fromkeys(labels, 0)

        def seen(stage: str, count: int) -> None:
            counts[stage] = counts.get(stage, 0) + count
            if stage in ("retrieval", "seeds"):  # one-shot stages: done when told
                if stage not in tasks:
                    tasks[stage] = bar.add_task("", total=None)
                bar.update(tasks[stage], description=f"{stage}: {counts[stage]} {labels[stage]}", total=1, completed=1)
                if stage == "seeds":
                    tasks["solves"] = bar.add_task("solves: 0 graph solves", total=None)
            elif stage in tasks:
                bar.update(tasks[stage], description=f"{stage}: {counts[stage]} {labels.get(stage, '')}".rstrip())

        try:
            with progress.listening(seen):
                yield
        except BaseException:  # the error's one line alone: no half-done display left before it
            bar.live.transient = True
            raise
        if "solves" in tasks:
            bar.update(tasks["solves"], total=max(1, counts["solves"]), completed=max(1, counts["solves"]))

