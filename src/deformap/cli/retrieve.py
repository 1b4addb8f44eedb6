"""``deformap retrieve QUERY REF``: image correspondences and seeds between two map files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from deformap.cli.common import (check_distinct_paths, check_output_file, config_option, console, load_config,
                                 load_map_pair, print_warnings)
from deformap.retrieval import front_end_names


def retrieval_report(query: Any, reference: Any, config: Any) -> dict[str, Any]:
    """Run retrieval with ``config.retrieval.front_end`` and build the JSON payload: the keys docs/retrieval.md lists,
    all of C (``pairs``, ``distances``), ``seconds_fit`` / ``seconds_search``, names and config."""
    import time

    from deformap.retrieval import build_index, ground_truth_precision

    start = time.perf_counter()
    index = build_index(reference.descriptors, config, reference.name)
    result = index.search(query.descriptors, query.name)
    seconds = time.perf_counter() - start
    radius = config.match_radius_m
    payload = result.to_dict(include_pairs=True, include_timing=True)
    payload["correspondence_precision"] = ground_truth_precision(
        query.ground_truth, reference.ground_truth, result.pairs, radius)
    payload["seed_precision"] = ground_truth_precision(query.ground_truth, reference.ground_truth, result.seeds, radius)
    payload.update({
        "query": query.name,
        "reference": reference.name,
        "method": config.retrieval.front_end,
        "seconds": seconds,
        "config": config.to_dict(),
        "seed": None,  # retrieval draws no random numbers from a generator it does not record
    })
    return payload


def _fraction(value: float | None) -> str:
    return "n/a (no ground truth)" if value is None else f"{value:.3f}"


def register(group: click.Group) -> None:
    """Add the ``retrieve`` command to the CLI group."""

    @group.command("retrieve")
    @click.argument("query_file", metavar="QUERY", type=click.Path(dir_okay=False, path_type=Path))
    @click.argument("reference_file", metavar="REF", type=click.Path(dir_okay=False, path_type=Path))
    @click.option("--retrieval", "front_end", type=click.Choice(front_end_names()), default=None,
                  help="Front-end (overrides the config's 'retrieval'; docs/retrieval.md).")
    @click.option("--brute-force", is_flag=True, help="Same as --retrieval exact: exact L2 k-NN over all reference images.")
    @click.option("--json", "json_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Write the counters, seeds, all pairs, timings and precisions to this JSON file (atomically).")
    @config_option
    def retrieve_command(query_file: Path, reference_file: Path, front_end: str | None, brute_force: bool,
                         json_file: Path | None, config_file: Path | None) -> None:
        """Retrieve image correspondences C and seeds of QUERY against REF (map files).

        Prints how many query images found candidates, how many correspondences there are and,
        when both maps carry ground truth, the fraction of correspondences and of seeds whose two
        poses lie within match_radius_m in ground truth.
        """
        from deformap.atomic import write_json
        from deformap.diagnostics import count_warnings
        from deformap.errors import InputError

        check_output_file(json_file, "--json")
        check_distinct_paths({"QUERY": query_file, "REF": reference_file, "--config": config_file}, {"--json": json_file})
        config = load_config(config_file)
        if brute_force and front_end not in (None, "exact"):
            raise InputError(f"--brute-force contradicts --retrieval {front_end}: give one of them")
        if brute_force or front_end is not None:  # recorded in the output's config
            config = config.replace(retrieval="exact" if brute_force else front_end)
        query, reference = load_map_pair(query_file, reference_file)
        payload = retrieval_report(query, reference, config)
        console.print(
            f"[bold]retrieve[/bold] {query.name} ({payload['queries']} images) -> {reference.name} "
            f"({len(reference)} images), front-end {payload['method']} in {payload['seconds']:.2f} s "
            f"(fit {payload['seconds_fit']:.2f} s, search {payload['seconds_search']:.2f} s)"
        )
        console.print(f"  query images with candidates: {payload['queries_with_candidates']} / {payload['queries']}")
        console.print(f"  correspondences: {payload['correspondences']}   seeds: {len(payload['seeds'])}")
        console.print(f"  buckets probed: {payload['buckets_probed']}   dropped by the cap: {payload['buckets_dropped']}"
                      f"   candidates compared: {payload['candidates_compared']}")
        console.print(f"  correspondences within {config.match_radius_m:g} m in ground truth: "
                      f"{_fraction(payload['correspondence_precision'])}")
        console.print(f"  seeds within {config.match_radius_m:g} m in ground truth: {_fraction(payload['seed_precision'])}")
        print_warnings(count_warnings(payload["correspondences"], payload["buckets_probed"],
                                      payload["buckets_dropped"], config.retrieval.bucket_cap))
        if json_file is not None:
            write_json(json_file, payload)
            console.print(f"  wrote {json_file}")
