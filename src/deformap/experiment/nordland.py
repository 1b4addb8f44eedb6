"""Map-matching tasks with real appearance: Nordland railway, winter queries vs summer references.

Data: ``nordland_64x32_summer_winter`` (see its PROVENANCE.md): 3,576 frame-aligned 64x32 grey
thumbnails per season, ``summer[k]`` and ``winter[k]`` showing the same place. There is no metric
pose, so the frames get a synthetic track geometry, stated here and recorded in every task:

- **Spacing**: consecutive frames are ``frame_spacing_m`` apart along the track (default 6 m,
  ``config.extra["nordland_frame_spacing_m"]``). With the match radius D = 10 m this makes a
  frame and its two neighbours "the same place" (6 m < D) and frames two apart different ones
  (12 m > D), so ground-truth correspondence is "same frame, give or take one". The true spacing
  of the thumbnails is unknown (PROVENANCE: likely ~10 s of travel); 6 m is a choice, not a fact.
- **Curvature**: the heading along the track is a sum of four sinusoids of the travelled distance
  s, ``θ(s) = Σ a_k sin(2π s / λ_k + φ_k)``, wavelengths λ_k uniform in [1.5, 8] km, amplitudes
  summing to 0.9 rad, phases uniform (all drawn from the seed). Curvature is then smooth (no
  kinks, like a railway's transition curves) with radius at least ``λ_min / (2π · 0.9)`` ≈ 265 m,
  and since |θ| < π/2 the track always advances along x: it never comes back near itself, so every
  map is loop-less by construction (two frames 100 m of travel apart are at least 62 m apart).
- **Ground truth**: one track, shared by both seasons by frame index: pose k of the winter map and
  pose k of the summer map are the same world pose, so the ground-truth correspondence of a query
  frame is the same reference frame.
- **Odometry**: the noise of docs/design.md, "Benchmark" (``deformap.odometry.simulate_odometry`` with the config's
  noise fields) on the frame-to-frame motion; "uncertain" tasks have both maps noisy, "precise"
  tasks a reference from exact odometry (``odometry.exact_odometry``) and the same noisy query.
- **Descriptors**: the weight-free patch-normalised descriptor (SeqSLAM's, 64x32, 8x8 patches) of
  each thumbnail, computed once per frame for the whole route.
- **Windows**: the usable route (frames 17 to 3561: the train stands still, with repeated images,
  before and after) is cut into 5 equal sections; each section gives ``pairs`` window pairs, so
  ``pairs`` = 10 makes 50 tasks per scenario. A pair is a winter query window of 200-350 frames
  and a summer reference window of 200-350 frames overlapping it by 30-80% of the query (at its
  start or its end, at random), all drawn from the seed.
- **View overlap**: the ground-truth travel distance along the reference between the first and the
  last reference frame that is also a query frame (the image correspondence used for building is
  "same frame index", decided from ground truth, as docs/design.md, "Benchmark" allows for building).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.config import Config
from deformap.errors import InputError
from deformap.kinds import Scenario
from deformap.features.patchnorm import PatchNormSpec, patchnorm_descriptors
from deformap.io.map import write_map
from deformap.io.nordland import DATA_FILE, DATASET, read_nordland
from deformap.maps import Map
from deformap.odometry import exact_odometry, simulate_odometry

QUERY_SEASON = "winter"
REFERENCE_SEASON = "summer"
DEFAULT_FRAME_SPACING_M = 6.0
FIRST_FRAME = 17
"""Index of the first moving frame (0-16 repeat one image: the train stands still)."""
END_FRAME = 3562
"""One past the last moving frame (winter repeats its last image from 3562 on)."""
SECTIONS = 5
WINDOW_FRAMES = (200, 350)
OVERLAP_FRACTION = (0.3, 0.8)
HEADING_AMPLITUDE_RAD = 0.9
WAVELENGTH_M = (1500.0, 8000.0)
HEADING_TERMS = 4


def track_geometry(n_frames: int, spacing_m: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """(n_frames, 3) world poses of a smooth, never-returning track (see the module docstring).

    Frame k sits at travel distance ``k * spacing_m``; its heading is the track's tangent there.
    Each step is the chord between consecutive frames, taken at the mean of their headings.
    """
    wavelengths = rng.uniform(*WAVELENGTH_M, HEADING_TERMS)
    phases = rng.uniform(0.0, 2.0 * np.pi, HEADING_TERMS)
    weights = rng.uniform(0.5, 1.0, HEADING_TERMS)
    amplitudes = HEADING_AMPLITUDE_RAD * weights / weights.sum()
    s = np.arange(n_frames) * spacing_m
    heading = (amplitudes * np.sin(2.0 * np.pi * s[:, None] / wavelengths + phases)).sum(axis=1)
    mid = 0.5 * (heading[1:] + heading[:-1])
    steps = spacing_m * np.column_stack([np.cos(mid), np.sin(mid)])
    xy = np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return np.column_stack([xy, heading])


def plan_windows(pairs: int, rng: np.random.Generator) -> list[tuple[int, int, int, int, int]]:
    """``pairs`` window pairs per section: (section, query start, query stop, ref start, ref stop), frame indices."""
    bounds = np.linspace(FIRST_FRAME, END_FRAME, SECTIONS + 1).round().astype(int)
    plans = []
    for section in range(SECTIONS):
        lo, hi = int(bounds[section]), int(bounds[section + 1])
        made = 0
        while made < pairs:  # rejection sampling; a draw fits a section in over half the tries
            q_len = int(rng.integers(WINDOW_FRAMES[0], WINDOW_FRAMES[1] + 1))
            r_len = int(rng.integers(WINDOW_FRAMES[0], WINDOW_FRAMES[1] + 1))
            overlap = int(round(rng.uniform(*OVERLAP_FRACTION) * q_len))
            span = q_len + r_len - overlap
            if span > hi - lo:
                continue
            start = int(rng.integers(lo, hi - span + 1))
            if rng.random() < 0.5:  # reference overlaps the end of the query
                q0, r0 = start, start + q_len - overlap
            else:  # reference overlaps the start of the query
                r0, q0 = start, start + r_len - overlap
            plans.append((section, q0, q0 + q_len, r0, r0 + r_len))
            made += 1
    return plans


def _window_map(
    name: str,
    season: str,
    window: tuple[int, int],
    truth: NDArray[np.float64],
    descriptors: NDArray[np.float32],
    frames: NDArray[np.int64],
    odometry: tuple[NDArray[np.float64], NDArray[np.float64]],
    metadata: dict[str, Any],
) -> Map:
    a, b = window
    odo, cov = odometry
    return Map.from_odometry(
        name,
        odo,
        cov,
        descriptors[a:b],
        ground_truth=truth[a:b],
        image_names=tuple(f"{season}/images-{int(f):05d}.png" for f in frames[a:b]),
        metadata={**metadata, "season": season, "frame_index_start": a, "frame_index_stop": b},
    )


def build_nordland(out_dir: Path, config: Config, seed: int, pairs: int, data_dir: Path) -> list[dict[str, Any]]:
    """Write the Nordland map-matching tasks under ``out_dir/maps/`` and return their records.

    Args:
        out_dir: the benchmark folder; map files go to ``out_dir/maps/<id>_{query,reference}.npz``.
        config: odometry noise fields and ``extra["nordland_frame_spacing_m"]`` are used.
        seed: seeds the track, the windows and the odometry noise.
        pairs: window pairs per route section (5 sections; each pair gives an uncertain and a precise task).
        data_dir: the ``nordland_64x32_summer_winter`` folder.

    Returns:
        One record per task: ``{"id", "query", "reference", "scenario", "view_overlap_m",
        "query_length_m", "reference_length_m", "query_session", "reference_session",
        "query_poses", "reference_poses", "source"}`` (map paths relative to ``out_dir``).
    """
    if not isinstance(pairs, int) or pairs < 1:
        raise InputError(f"--pairs: must be a positive integer, got {pairs!r}")
    spacing = config.extra.get("nordland_frame_spacing_m", DEFAULT_FRAME_SPACING_M)
    if not isinstance(spacing, (int, float)) or not spacing > 0:
        raise InputError(f"config extra 'nordland_frame_spacing_m': must be a positive number, got {spacing!r}")
    data = read_nordland(data_dir)
    if data.summer.shape[0] < END_FRAME:
        raise InputError(f"{Path(data_dir) / DATA_FILE}: {data.summer.shape[0]} frames, expected at least {END_FRAME}")
    spec = PatchNormSpec()
    descriptors = {
        QUERY_SEASON: patchnorm_descriptors(data.winter, spec),
        REFERENCE_SEASON: patchnorm_descriptors(data.summer, spec),
    }
    rng = np.random.default_rng(seed)
    truth = track_geometry(data.summer.shape[0], float(spacing), rng)
    plans = plan_windows(pairs, rng)
    noise = config.odometry
    maps_dir = Path(out_dir) / "maps"
    geometry = {
        "frame_spacing_m": float(spacing),
        "heading": f"sum of {HEADING_TERMS} sinusoids, wavelengths {WAVELENGTH_M[0]:g}-{WAVELENGTH_M[1]:g} m, "
                   f"amplitudes summing to {HEADING_AMPLITUDE_RAD} rad",
        "ground_truth": "shared by frame index (same frame = same place)",
    }
    records: list[dict[str, Any]] = []
    for number, (section, q0, q1, r0, r1) in enumerate(plans):
        # one generator per pair and role: a task's noise does not depend on how many came before
        q_odo = simulate_odometry(truth[q0:q1], noise, np.random.default_rng([seed, number, 0]))
        r_noisy = simulate_odometry(truth[r0:r1], noise, np.random.default_rng([seed, number, 1]))
        shared = np.arange(max(q0, r0), min(q1, r1))
        overlap_m = float(se2.travel_distance(truth[shared])[-1]) if shared.size else 0.0
        source = {
            "dataset": DATASET,
            "section": section,
            "query_frames": [q0, q1],
            "reference_frames": [r0, r1],
            "shared_frames": [int(shared[0]), int(shared[-1]) + 1] if shared.size else None,
            "descriptor": spec.record(),
            **geometry,
        }
        for scenario, r_odo in ((Scenario.UNCERTAIN.value, r_noisy), (Scenario.PRECISE.value, exact_odometry(truth[r0:r1]))):
            task_id = f"nordland-{number:03d}-{scenario}"
            meta = {"source": "nordland", "task": task_id, "scenario": scenario, **geometry}
            query = _window_map(f"{task_id}-query", QUERY_SEASON, (q0, q1), truth, descriptors[QUERY_SEASON],
                                data.frames, q_odo, meta)
            reference = _window_map(f"{task_id}-reference", REFERENCE_SEASON, (r0, r1), truth,
                                    descriptors[REFERENCE_SEASON], data.frames, r_odo, meta)
            write_map(maps_dir / f"{task_id}_query.npz", query)
            write_map(maps_dir / f"{task_id}_reference.npz", reference)
            records.append({
                "id": task_id,
                "query": f"maps/{task_id}_query.npz",
                "reference": f"maps/{task_id}_reference.npz",
                "scenario": scenario,
                "view_overlap_m": overlap_m,
                "query_length_m": query.length_m(),
                "reference_length_m": reference.length_m(),
                "query_session": QUERY_SEASON,
                "reference_session": REFERENCE_SEASON,
                "query_poses": len(query),
                "reference_poses": len(reference),
                "source": source,
            })
    return records
