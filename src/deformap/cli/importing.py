"""``deformap import POSES -o MAP.npz``: a map file from one's own trajectory and images."""

from __future__ import annotations

from pathlib import Path

import click

from deformap.cli.common import (check_distinct_paths, check_output_file, config_option, console, image_source_inputs,
                                 load_config)
from deformap.io.trajectory import format_names

CACHE_DIRNAME = ".deformap-cache"


def register(group: click.Group) -> None:
    """Add the ``import`` command to the CLI group."""

    @group.command("import")
    @click.argument("poses_file", metavar="POSES", type=click.Path(dir_okay=False, path_type=Path))
    @click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
                  help="Map file to write (.npz), in an existing folder.")
    @click.option("--format", "fmt", type=click.Choice(format_names()), default=None,
                  help="Format of POSES (default: guessed from its first line).")
    @click.option("--times", "times_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="KITTI only: the times file (one time in seconds per pose line).")
    @click.option("--plane", default=None,
                  help="Ground plane of 3-D poses: two world axes, e.g. xy or xz (default: TUM xy, KITTI xz).")
    @click.option("--forward", default=None,
                  help="Body axis whose direction in the plane is the heading (default: TUM x, KITTI z).")
    @click.option("--images", "images_src", default=None,
                  help="Folder of images (natural name order) or list file (one path per line).")
    @click.option("--descriptors", "desc_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Descriptor file (deformap features output) instead of computing descriptors; "
                       "its images are matched to poses by file name.")
    @click.option("--match-images", type=click.Choice(["auto", "time", "order"]), default="auto", show_default=True,
                  help="time: nearest image by the time in its file name; order: image i is pose i; "
                       "auto: order when there are as many images as poses, else time.")
    @click.option("--image-time-scale", type=float, default=1.0, show_default=True,
                  help="Seconds per unit of the number in image file names (1e-6 for microseconds).")
    @click.option("--tolerance", type=click.FloatRange(min=0.0), default=0.02, show_default=True,
                  help="Largest time difference (s) of a pose and its image or ground-truth pose.")
    @click.option("--downsample", is_flag=True, help="Keep about one pose per pose_spacing_m metres (config).")
    @click.option("--name", default=None, help="Map name (default: the file name of POSES without its ending).")
    @click.option("--ground-truth", "gt_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Ground-truth trajectory (any of the formats; in its own format's plane unless "
                       "--plane/--forward are given), for evaluation.")
    @click.option("--ground-truth-format", type=click.Choice(format_names()), default=None,
                  help="Format of --ground-truth (default: guessed).")
    @click.option("--model", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="CNN weights for the descriptors (.pth or .onnx; default: the weight-free descriptor).")
    @click.option("--layer", default=None, help="CNN layer (with --model; default fc6).")
    @click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True,
                  help="Where the CNN runs (auto: a GPU when one is present).")
    @click.option("--cache", "cache_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
                  help=f"Descriptor cache folder (default: {CACHE_DIRNAME} beside the output).")
    @click.option("--no-cache", is_flag=True, help="Neither read nor write the descriptor cache.")
    @click.option("--json", "json_file", type=click.Path(dir_okay=False, path_type=Path), default=None,
                  help="Write the import report to this JSON file.")
    @config_option
    def import_command(poses_file: Path, output: Path, fmt: str | None, times_file: Path | None,
                       plane: str | None, forward: str | None, images_src: str | None, desc_file: Path | None,
                       match_images: str, image_time_scale: float, tolerance: float, downsample: bool,
                       name: str | None, gt_file: Path | None, ground_truth_format: str | None,
                       model: Path | None, layer: str | None, device: str, cache_dir: Path | None,
                       no_cache: bool, json_file: Path | None, config_file: Path | None) -> None:
        """Build a map file from POSES (TUM, KITTI, g2o 2-D or CSV t,x,y,theta) and its images.

        3-D poses are projected to the ground plane (TUM: x-y and yaw; KITTI: camera x-z and the
        heading of its forward axis; --plane/--forward choose another). Odometry is the motion
        between consecutive poses with the config's noise model as covariance, or for g2o the
        file's sequential edges with their information; g2o loop-closure edges are left out (a
        map is loop-less) and counted. Images are matched to poses by time or order; their
        descriptors are computed (cached) or read from --descriptors. Any bad line is named by
        file, line and field; nothing is written then.
        """
        from deformap.atomic import write_json
        from deformap.errors import InputError
        from deformap.io.importer import ImageList, ImportRequest, import_map
        from deformap.io.descriptors import read_descriptors
        from deformap.io.map import write_map
        from deformap.io.poses import parse_plane
        from deformap.io.trajectory import TRAJECTORY_FORMATS, guess_format

        check_output_file(output, "--output", new_folders=False)
        check_output_file(json_file, "--json", new_folders=False)
        check_distinct_paths({"POSES": poses_file, "--times": times_file, "--descriptors": desc_file,
                              "--ground-truth": gt_file, "--model": model, "--config": config_file,
                              "--images": None if images_src is None else image_source_inputs([images_src])},
                             {"--output": output, "--json": json_file})
        if image_time_scale <= 0:
            raise InputError(f"--image-time-scale: must be positive, got {image_time_scale!r}")
        config = load_config(config_file)
        actual = fmt or guess_format(poses_file)
        if times_file is not None and actual != "kitti":
            raise InputError(f"--times {times_file}: only KITTI pose files take a times file (POSES is {actual})")
        chosen_plane = None  # None: each file in its own format's plane (TUM xy, KITTI xz)
        if plane is not None or forward is not None:
            if TRAJECTORY_FORMATS[actual].plane is None:
                raise InputError(f"--plane/--forward: {poses_file} is {actual}, planar already; the options apply "
                                 "to TUM and KITTI poses")
            try:
                chosen_plane = parse_plane(plane, forward, TRAJECTORY_FORMATS[actual].plane)
            except ValueError as exc:
                raise InputError(f"--plane/--forward: {exc}") from None
        images = None
        refs = None
        if images_src is not None:
            from deformap.features.images import list_images

            refs = list_images([images_src])
            images = ImageList(tuple(r.name for r in refs), tuple(r.path for r in refs), images_src)
        descriptors = read_descriptors(desc_file) if desc_file is not None else None

        def describe(indices: list[int]):  # type: ignore[no-untyped-def]
            from deformap.features.cache import DescriptorCache
            from deformap.features.extract import extract_descriptors, make_extractor

            assert refs is not None
            extractor = make_extractor(model, layer, device, None)
            cache = None if no_cache else DescriptorCache(cache_dir if cache_dir is not None
                                                          else output.parent / CACHE_DIRNAME)
            result = extract_descriptors([refs[i] for i in indices], extractor, cache)
            console.print(f"  descriptors: {len(result.image_names)} images, {result.dim}-d "
                          f"{result.extractor['kind']}; {result.cached} from the cache, {result.computed} computed")
            return result.to_descriptor_set()

        request = ImportRequest(
            poses=poses_file, format=actual, plane=chosen_plane, times=times_file, name=name, images=images,
            descriptors=descriptors, descriptors_path=desc_file, ground_truth=gt_file,
            ground_truth_format=ground_truth_format, match_images=match_images, image_time_scale=image_time_scale,
            tolerance_s=tolerance, downsample=downsample,
        )
        m, report = import_map(request, config, describe if refs is not None and descriptors is None else None)
        write_map(output, m)
        im = report["images"]
        how = (f"by time: {im['matched']} of {report['poses_read']} poses matched, |dt| max {im['max_dt_s']:.4g} s, "
               f"median {im['median_dt_s']:.4g} s, {im['poses_without_image']} poses without an image"
               if im["method"] == "time" else f"by order: {im['matched']} images")
        console.print(f"[bold]import[/bold] {poses_file} ({report['format']}, {report['projection']}): "
                      f"{report['poses_read']} poses read, {len(m)} in the map"
                      + (f" (down-sampled to {config.pose_spacing_m:g} m)" if downsample else ""))
        console.print(f"  images {how}")
        console.print(f"  odometry covariance from the {report['odometry_covariance']}"
                      + (f"; {report['loop_edges_dropped']} loop-closure edges left out (a map is loop-less)"
                         if report["loop_edges_dropped"] else ""))
        console.print(f"  wrote {output}" + (" with ground truth" if m.ground_truth is not None else ""))
        if json_file is not None:
            write_json(json_file, {**report, "output": str(output), "name": m.name, "config": config.to_dict(),
                                   "seed": None})
            console.print(f"  wrote {json_file}")
