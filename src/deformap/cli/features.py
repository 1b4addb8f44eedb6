"""``deformap features IMAGES... -o OUT``: one image descriptor per image, into a descriptor or map file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from deformap.cli.common import (ProgressDisplay, check_distinct_paths, check_output_file, check_output_folder, config_option,
                                  console,
                                  image_source_inputs, load_config, load_map_arg)

CACHE_DIRNAME = ".deformap-cache"


def _parse_size(value: str | None) -> tuple[int, int] | None:
    if value is None:
        return None
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 64x32, got {value!r}") from None
    return w, h


def register(group: click.Group) -> None:
    """Add the ``features`` command to the CLI group."""

    @group.command("features")
    @click.argument("sources", metavar="IMAGES...", nargs=-1, required=True)
    @click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="Descriptor file to write (.npz); with --map, the new map file.")
    @click.option("--map", "map_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Map file whose descriptors are replaced (image i -> pose i); the result goes to -o.")
    @click.option("--model", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="CNN weights: AlexNet .pth state_dict (PyTorch) or exported .onnx (ONNX Runtime). "
                       "Default: the weight-free patch-normalised descriptor.")
    @click.option("--layer", default=None, help="CNN layer to read out (conv1..conv5, pool5, fc6, fc7, fc8); default fc6.")
    @click.option("--batch", type=click.IntRange(min=1), default=32, show_default=True, help="Images computed together.")
    @click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True,
                  help="Where the CNN runs (auto: a GPU when one is present).")
    @click.option("--size", "size", default=None, help="Weight-free descriptor: thumbnail WIDTHxHEIGHT (default 64x32).")
    @click.option("--patch", type=click.IntRange(min=1), default=None, help="Weight-free descriptor: patch side in pixels (default 8).")
    @click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
                  help=f"Descriptor cache folder (default: {CACHE_DIRNAME} beside the output).")
    @click.option("--no-cache", is_flag=True, help="Neither read nor write the cache.")
    @click.option("--skip-bad", is_flag=True, help="Leave unreadable images out (recorded) instead of failing.")
    @click.option("--json", "json_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Write images, dim, seconds, cached and the model record to this JSON file.")
    @config_option
    def features_command(sources: tuple[str, ...], output: Path, map_file: Path | None, model: Path | None,
                         layer: str | None, batch: int, device: str, size: str | None, patch: int | None,
                         cache_dir: Path | None, no_cache: bool, skip_bad: bool, json_file: Path | None,
                         config_file: Path | None) -> None:
        """Describe each image of IMAGES (folders, list files or image files, in that order).

        A folder is read in natural file-name order; a list file (.txt/.lst/.list) names one image
        per line, relative to its own folder. Without --map the descriptors go to a descriptor
        file (.npz: descriptors, image_names, extractor record); with --map MAPFILE a copy of the
        map with its descriptors replaced is written to -o (the image count must equal the pose count).
        """
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

        from deformap.atomic import write_json
        from deformap.features.cache import DescriptorCache
        from deformap.io.descriptors import write_descriptors
        from deformap.features.extract import attach_to_map, check_map_images, extract_descriptors, make_extractor
        from deformap.features.images import list_images
        from deformap.features.patchnorm import PatchNormSpec
        from deformap.io.map import write_map

        check_output_file(output, "--output")
        check_output_file(json_file, "--json")
        refs = list_images(sources)
        check_distinct_paths({"--map": map_file, "--model": model, "--config": config_file,
                              "IMAGES": image_source_inputs(sources)}, {"--output": output, "--json": json_file})
        if not no_cache:
            check_output_folder(cache_dir if cache_dir is not None else output.parent / CACHE_DIRNAME, "--cache")
        config = load_config(config_file)
        base_map = load_map_arg(map_file) if map_file is not None else None
        if base_map is not None and not skip_bad:
            check_map_images(base_map, [r.name for r in refs])  # fail before any work
        spec = None
        wh = _parse_size(size)
        if wh is not None or patch is not None:
            default = PatchNormSpec()
            spec = PatchNormSpec(width=wh[0] if wh else default.width, height=wh[1] if wh else default.height,
                                 patch=patch if patch is not None else default.patch)
        extractor = make_extractor(model, layer, device, spec)
        cache = None if no_cache else DescriptorCache(cache_dir if cache_dir is not None else output.parent / CACHE_DIRNAME)

        with ProgressDisplay(TextColumn("describing"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                      console=console, transient=True) as bar:
            task = bar.add_task("images", total=len(refs))
            result = extract_descriptors(refs, extractor, cache, batch=batch, skip_bad=skip_bad,
                                         progress=lambda n: bar.advance(task, n))

        if base_map is not None:
            write_map(output, attach_to_map(base_map, result))
        else:
            write_descriptors(output, result.to_descriptor_set())
        record = result.extractor
        console.print(
            f"[bold]features[/bold] {len(result.image_names)} images -> {result.dim}-d {record['kind']} "
            f"({record['model_id']}, layer {record['layer']}) in {result.seconds:.2f} s; "
            f"{result.cached} from the cache, {result.computed} computed"
        )
        for name, reason in result.skipped:
            console.print(f"  skipped {name}: {reason}")
        console.print(f"  wrote {output}" + (f" (map {base_map.name} with new descriptors)" if base_map else ""))
        if json_file is not None:
            payload: dict[str, Any] = {
                "images": len(result.image_names),
                "dim": result.dim,
                "seconds": result.seconds,
                "cached": result.cached,
                "computed": result.computed,
                "skipped": [{"name": n, "reason": r} for n, r in result.skipped],
                "output": str(output),
                "map": None if map_file is None else str(map_file),
                "cache": None if cache is None else str(cache.root),
                "model": record,
                "config": config.to_dict(),
                "seed": None,  # extraction draws no random numbers
            }
            write_json(json_file, payload)
            console.print(f"  wrote {json_file}")

