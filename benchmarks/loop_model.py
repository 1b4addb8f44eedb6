"""The loop model measured: F@1 of methods against the loop constraint's sigmas, on one built benchmark.

    PYTHONPATH=src python benchmarks/loop_model.py --bench DIR --out OUT \\
        [--methods multiple,pcm,gnc] [--scenario uncertain] [--jobs 1]

DIR is a benchmark built with ``deformap bench --build`` (e.g. ``--data synthetic --pairs 3
--seed 1``: choose the default on that build, report the others with it). For each loop model
the script writes OUT/<model>/manifest.json, a copy of DIR's manifest whose config differs only in
``loop_sigma_xy_m`` and ``loop_sigma_theta_rad`` and whose tasks are those of ``--scenario``
(all when omitted), links DIR's maps (the loop model plays no part in building them), runs the
methods with ``deformap.experiment.run.run_benchmark`` (``resume``: a model already run is kept)
and prints a table of mean F@1 per model and method; OUT/loop_model.json holds the table.

Models (MODELS): position sigma 0.5, 1, 2, 5 and 10 m with the config's heading sigma, and
"position only": position sigma 1 m (and 5 m, the default since the study) with a heading sigma
of 1000 rad, which leaves the loop's relative heading free.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from deformap.atomic import write_json
from deformap.config import Config
from deformap.experiment.run import load_results, run_benchmark

FREE_HEADING_RAD = 1000.0
"""A heading sigma this large leaves a loop's relative heading free: it constrains position only."""
MODELS: dict[str, tuple[float, float | None]] = {
    "xy0.5": (0.5, None),
    "xy1": (1.0, None),
    "xy2": (2.0, None),
    "xy5": (5.0, None),
    "xy10": (10.0, None),
    "xy1-position-only": (1.0, FREE_HEADING_RAD),
    "xy5-position-only": (5.0, FREE_HEADING_RAD),
}
"""Model name -> (loop_sigma_xy_m, loop_sigma_theta_rad; None keeps the config's)."""


def prepare(bench: Path, out: Path, name: str, sigma_xy: float, sigma_theta: float | None,
            scenario: str | None) -> Path:
    """OUT/<name>: the manifest with this loop model (and only ``scenario``'s tasks), DIR's maps linked."""
    manifest = json.loads((bench / "manifest.json").read_text())
    config = Config.from_dict(manifest["config"])
    config = config.replace(loop_sigma_xy_m=sigma_xy,
                            loop_sigma_theta_rad=config.loops.sigma_theta_rad if sigma_theta is None else sigma_theta)
    manifest["config"] = config.to_dict()
    if scenario is not None:
        manifest["tasks"] = [t for t in manifest["tasks"] if t["scenario"] == scenario]
    manifest["loop_model"] = {"name": name, "built_from": str(bench)}
    target = out / name
    target.mkdir(parents=True, exist_ok=True)
    maps = target / "maps"
    if not maps.exists():
        os.symlink((bench / "maps").resolve(), maps)
    write_json(target / "manifest.json", manifest)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bench", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--methods", default="multiple,pcm,gnc")
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    table: dict[str, dict[str, float]] = {}
    for name in [m for m in args.models.split(",") if m]:
        sigma_xy, sigma_theta = MODELS[name]
        target = prepare(args.bench, args.out, name, sigma_xy, sigma_theta, args.scenario)
        run_benchmark(target, jobs=args.jobs, resume=True, methods=methods)
        _, results = load_results(target)
        table[name] = {m: float(np.mean([r["methods"][m]["f_measure"]["1"] for r in results])) for m in methods}
        table[name]["tasks"] = len(results)
        print(f"{name:>20}: " + "  ".join(f"{m} {table[name][m]:.3f}" for m in methods), flush=True)
    write_json(args.out / "loop_model.json", {"bench": str(args.bench), "scenario": args.scenario,
                                              "methods": methods, "models": {k: list(v) for k, v in MODELS.items()},
                                              "f_at_1": table})
    print("| loop model | " + " | ".join(methods) + " |")
    print("|---|" + "---|" * len(methods))
    for name, row in table.items():
        print(f"| {name} | " + " | ".join(f"{row[m]:.3f}" for m in methods) + " |")


if __name__ == "__main__":
    main()
