"""``deformap solve GRAPH.g2o -o OUT.json``: robust loop selection for a 2-D pose graph (docs/solve.md)."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import check_output_file, console


def register(group: click.Group) -> None:
    """Add the ``solve`` command to the CLI group."""
    from deformap.posegraph2d.methods import DEFAULT_METHOD, method_names

    @group.command("solve")
    @click.argument("graph_file", metavar="GRAPH.g2o", type=click.Path(dir_okay=False, path_type=Path))
    @click.option("-o", "--out", "out_json", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="JSON of the solved poses and every candidate loop's decision.")
    @click.option("--method", type=click.Choice(list(method_names())), default=DEFAULT_METHOD, show_default=True,
                  help="Loop selection method (docs/solve.md).")
    @click.option("--g2o", "out_g2o", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Also write the solved graph: poses, odometry and the loops kept.")
    @click.option("--tum", "out_tum", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Also write the solved poses as a TUM trajectory (timestamp = vertex id).")
    @click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help='JSON file whose "solve" object overrides the parameters (docs/solve.md).')
    def solve_command(graph_file: Path, out_json: Path, method: str, out_g2o: Path | None, out_tum: Path | None,
                      config_file: Path | None) -> None:
        """Solve the 2-D pose graph GRAPH.g2o (VERTEX_SE2 optional, EDGE_SE2 with information
        matrices, FIX): edges between consecutive vertex ids are trusted odometry, every other
        edge a candidate loop that the method accepts or rejects. Metres and radians, in the
        graph's own frame (the first pose stays at its initial value)."""
        from deformap.atomic import write_json
        from deformap.posegraph2d.files import read_pose_graph, read_solve_params, write_solved_g2o, write_solved_tum
        from deformap.posegraph2d.solve import solve_graph

        for path, option in ((out_json, "-o"), (out_g2o, "--g2o"), (out_tum, "--tum")):
            check_output_file(path, option)
        params = read_solve_params(config_file)
        graph = read_pose_graph(graph_file)
        solved = solve_graph(graph, method, params)
        write_json(out_json, solved.payload())
        if out_g2o is not None:
            write_solved_g2o(out_g2o, graph, solved.selection.poses, solved.selection.inlier)
        if out_tum is not None:
            write_solved_tum(out_tum, graph, solved.selection.poses)
        console.print(f"[bold]solve[/bold] {method}: {len(graph)} poses, {solved.selection.inlier.sum()} of "
                      f"{len(graph.loops)} candidate loops kept, {solved.seconds:.2f} s "
                      f"({solved.cpu_seconds:.2f} s CPU)")
        for path in (out_json, out_g2o, out_tum):
            if path is not None:
                console.print(f"  wrote {path}")
