"""``deformap match QUERY REF --method M -o OUT [--plot PNG] [--keep-poses N]``: rank hypotheses."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import (check_distinct_paths, check_output_file, check_plot_file, config_option, console,
                                 load_config, load_map_pair, method_option, print_warnings)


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
    @config_option
    def match_command(query: Path, reference: Path, method: str, out: Path, plot: Path | None,
                      keep_poses: int, brute_force: bool, config_file: Path | None) -> None:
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
            f"{method}: {len(ranked)} hypotheses from {len(outcome.retrieval.pairs)} correspondences, "
            f"{ranked.solves} solves in {ranked.solve_seconds:.2f} s"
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
