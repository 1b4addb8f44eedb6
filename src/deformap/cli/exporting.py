"""``deformap export MATCH.json QUERY REF --rank N -o DIR --format F``: merged trajectories out."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import check_output_folder, config_option, console, match_config, load_map_pair
from deformap.io.trajectory import TRAJECTORY_FORMATS, format_names


def register(group: click.Group) -> None:
    """Add the ``export`` command to the CLI group."""

    @group.command("export")
    @click.argument("match_file", metavar="MATCH_FILE", type=click.Path(dir_okay=False, path_type=Path))
    @click.argument("query", metavar="QUERY", type=click.Path(dir_okay=False, path_type=Path))
    @click.argument("reference", metavar="REF", type=click.Path(dir_okay=False, path_type=Path))
    @click.option("--rank", type=click.IntRange(min=1), default=1, show_default=True,
                  help="Which hypothesis (1 = the best).")
    @click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True,
                  help="Folder to write query.<ext>, reference.<ext> (and merged.g2o) into.")
    @click.option("--format", "fmt", type=click.Choice(format_names()), default="tum",
                  show_default=True, help="Trajectory format of the files written.")
    @click.option("--plane", default=None, help="Ground plane to write 3-D poses in (default: TUM xy, KITTI xz).")
    @click.option("--forward", default=None, help="Body axis that points along the heading (default: TUM x, KITTI z).")
    @config_option
    def export_command(match_file: Path, query: Path, reference: Path, rank: int, out_dir: Path, fmt: str,
                       plane: str | None, forward: str | None, config_file: Path | None) -> None:
        """Write the merged query and reference trajectories of hypothesis --rank of MATCH_FILE, both
        in the reference map's frame, with the maps' timestamps where they have them. For g2o,
        also merged.g2o: both maps' odometry edges and the hypothesis's loop edges (loop
        information from the match's config unless --config is given), readable by any g2o tool.
        """
        from deformap.errors import InputError
        from deformap.io.exporter import export_hypothesis, pick_hypothesis
        from deformap.fingerprint import check_recorded_map
        from deformap.io.match import read_match
        from deformap.io.poses import parse_plane

        check_output_folder(out_dir, "--out")
        chosen = None
        if TRAJECTORY_FORMATS[fmt].plane is not None:
            try:
                chosen = parse_plane(plane, forward, TRAJECTORY_FORMATS[fmt].plane)
            except ValueError as exc:
                raise InputError(f"--plane/--forward: {exc}") from None
        elif plane is not None or forward is not None:
            raise InputError(f"--plane/--forward: {fmt} poses are planar already; the options apply to tum and kitti")
        stored = read_match(match_file)
        config = match_config(stored, match_file, config_file)
        q, r = load_map_pair(query, reference)
        for role, m, path in (("query", q, query), ("reference", r, reference)):  # the maps the match was made from
            check_recorded_map(stored.payload.get(role), m, role, path, match_file)
        h = pick_hypothesis(stored, rank, str(match_file), q, r)
        written = export_hypothesis(out_dir, fmt, h, q, r, config, chosen)
        console.print(f"[bold]export[/bold] {stored.method} rank {rank} (score {h.score}, {len(h.constraints)} loop "
                      f"constraints): {len(q)} query + {len(r)} reference poses in the reference frame, {fmt}")
        for path in written:
            console.print(f"  wrote {path}")
