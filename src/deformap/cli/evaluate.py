"""``deformap evaluate F QUERY REF --json G``: precision, recall and F of a match output."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import (check_distinct_paths, check_output_file, config_option, console, match_config,
                                 load_map_arg, print_warnings)


def register(cli: click.Group) -> None:
    @cli.command("evaluate")
    @click.argument("match_file", metavar="MATCH_FILE", type=click.Path(dir_okay=False, path_type=Path))
    @click.argument("query", metavar="QUERY", type=click.Path(dir_okay=False, path_type=Path))
    @click.argument("reference", metavar="REF", type=click.Path(dir_okay=False, path_type=Path))
    @click.option("--json", "json_out", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="JSON file of the top-X means.")
    @config_option
    def evaluate_command(match_file: Path, query: Path, reference: Path, json_out: Path,
                         config_file: Path | None) -> None:
        """Judge the ranked hypotheses of MATCH_FILE (a match output) against the ground truth of
        the map files QUERY and REF: mean precision, recall and F over the top-X hypotheses, and
        the absolute trajectory error (m) of each merged map after one SE(2) alignment of the whole
        merged map onto the ground truth (keys ate and per_hypothesis[].ate_*_m).

        Uses the match's recorded parameters (the radius D) unless --config is given.
        """
        import numpy as np
        from rich.table import Table

        from deformap.assessment import ranked_qualities, require_ground_truth
        from deformap.atomic import write_json
        from deformap.errors import InputError
        from deformap.evaluation import judgeable_depths, top_x_means
        from deformap.fingerprint import check_recorded_map
        from deformap.io.match import read_match
        from deformap.maps import same_session
        from deformap.session_evaluation import verdict_and_shape
        from deformap.trajectory_error import ALIGNMENT, merged_map_error, single_map_error

        check_output_file(json_out, "--json")
        check_distinct_paths({"MATCH_FILE": match_file, "QUERY": query, "REF": reference, "--config": config_file},
                             {"--json": json_out})
        stored = read_match(match_file)
        config = match_config(stored, match_file, config_file)
        q, r = load_map_arg(query), load_map_arg(reference)
        verified = [check_recorded_map(stored.payload.get(role), m, role, path, match_file)
                    for role, m, path in (("query", q, query), ("reference", r, reference))]
        if not all(verified):
            print_warnings([f"{match_file} records no content hash of its maps (written by an older deformap): "
                            "only the pose counts were checked against the maps given"])
        require_ground_truth(q, r)
        if same_session(q, r):
            console.print(f"{query} and {reference} are one session: judged on its revisits (ground truth more "
                          f"than loop_travel_m = {config.loop_travel_m:g} m apart in travel)")
        for h in stored.hypotheses:
            if h.correspondences.shape[0] != len(q):
                raise InputError(f"{match_file}: rank {h.rank} has {h.correspondences.shape[0]} correspondences "
                                 f"but the query map {query} has {len(q)} poses")
            if h.merged_reference is not None and h.merged_reference.shape[0] != len(r):
                raise InputError(f"{match_file}: rank {h.rank} field 'merged_poses.reference' has "
                                 f"{h.merged_reference.shape[0]} poses but the reference map {reference} has {len(r)}")
            outside = np.flatnonzero((h.correspondences < -1) | (h.correspondences >= len(r)))
            if outside.size:
                i = int(outside[0])
                raise InputError(f"{match_file}: rank {h.rank} field 'correspondences'[{i}] = "
                                 f"{int(h.correspondences[i])}: neither -1 nor a pose of the reference map "
                                 f"{reference} ({len(r)} poses)")
        qualities = ranked_qualities(q, r, stored.hypotheses, config)
        judged_x, unjudged_x = judgeable_depths(config.top_x, len(stored.hypotheses), len(qualities))
        if unjudged_x:
            kept = stored.payload.get("keep_poses")
            why = (f"only the top {len(qualities)} of {len(stored.hypotheses)} hypotheses carry merged poses"
                   + (f" (the match was written with --keep-poses {kept})" if isinstance(kept, int) else ""))
            if not judged_x:
                raise InputError(f"{match_file}: field 'hypotheses': nothing to judge at X = "
                                 f"{', '.join(map(str, unjudged_x))}: {why}; rerun match with "
                                 f"--keep-poses {max(config.top_x)}")
            print_warnings([f"X = {', '.join(map(str, unjudged_x))} not judged: {why}; rerun match with "
                            f"--keep-poses {max(config.top_x)} to judge them"])
        summary = top_x_means(qualities, judged_x)
        table = Table(title=f"{stored.method}: {len(qualities)} {'hypothesis' if len(qualities) == 1 else 'hypotheses'} judged")
        table.add_column("X", justify="right")
        for name in ("precision", "recall", "F"):
            table.add_column(name, justify="right")
        for x in judged_x:
            table.add_row(str(x), f"{summary.precision[x]:.3f}", f"{summary.recall[x]:.3f}", f"{summary.f_measure[x]:.3f}")
        console.print(table)
        # absolute trajectory error of each merged map (hypotheses with merged poses in the file)
        assert q.ground_truth is not None and r.ground_truth is not None
        errors = {h.rank: merged_map_error(h.merged_query, h.merged_reference, q.ground_truth, r.ground_truth)
                  for h in stored.hypotheses if h.merged_query is not None and h.merged_reference is not None}
        unmerged = {"query_m": single_map_error(q.poses, q.ground_truth),
                    "reference_m": single_map_error(r.poses, r.ground_truth)}
        best = errors.get(stored.hypotheses[0].rank) if stored.hypotheses else None
        if best is not None:
            console.print(f"ATE of the rank-1 merged map: query {best.query_m:.2f} m, reference {best.reference_m:.2f} m, "
                          f"both {best.merged_m:.2f} m (one SE(2) alignment of the whole merged map); each map's "
                          f"own estimate aligned alone: query {unmerged['query_m']:.2f} m, "
                          f"reference {unmerged['reference_m']:.2f} m")
        payload = summary.to_dict()
        payload.update({
            "method": stored.method, "match_file": str(match_file), "hypotheses_judged": len(qualities),
            "x_not_judged": list(unjudged_x), "maps_verified": all(verified),
            "per_hypothesis": [{"rank": h.rank, "tp": qq.tp, "fp": qq.fp, "fn": qq.fn,
                                "ate_query_m": errors[h.rank].query_m if h.rank in errors else None,
                                "ate_reference_m": errors[h.rank].reference_m if h.rank in errors else None,
                                "ate_merged_m": errors[h.rank].merged_m if h.rank in errors else None}
                               for h, qq in zip(stored.hypotheses, qualities)],
            "ate": {"alignment": ALIGNMENT, "rank_1": None if best is None else best.to_dict(),
                    "unmerged": {**unmerged, "alignment": "each map's own poses aligned alone onto its ground truth"}},
            "config": config.to_dict(), "seed": None,
        })
        top = stored.hypotheses[0] if stored.hypotheses else None
        merged = None if top is None or top.merged_query is None else (top.merged_query, top.merged_reference)
        whole = verdict_and_shape(stored.payload, q, r, config, merged, qualities[0].precision if qualities else None)
        payload.update(whole)
        right = whole["verdict_right"]
        console.print(f"verdict {whole['verdict']!r}: " + ("not judged (a partial pair)" if right is None else
                                                           "right" if right else "WRONG")
                      + f" ({whole['verdict_truth']['street']}, {whole['verdict_truth']['shared_street_m']:.0f} m)")
        write_json(json_out, payload)
        console.print(f"  wrote {json_out}")
