"""Building the paper's benchmark (docs/design.md, "Benchmark"): from sessions to saved task maps and a manifest.

Steps: down-sample each session (about one pose per ``Config.pose_spacing_m``); cut it into
loop-less candidate maps (:func:`deformap.experiment.tasks.loopless_segments`, the 100 m rule with
ground-truth co-visibility); for each ordered session pair keep the ``pairs`` candidate pairs with
the largest view overlap (0 excluded); write each pair's maps: the query from noisy odometry, and
the reference twice, noisy (``uncertain`` scenario) and exact (``precise`` scenario). Every random
draw comes from a generator seeded by ``(seed, pair number, role)``, and map files are written
byte-deterministically, so a rebuild with the same seed gives identical files.

Layout of ``DIR``: ``manifest.json`` and ``maps/<pair>_query.npz``,
``maps/<pair>_reference_uncertain.npz``, ``maps/<pair>_reference_precise.npz``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.atomic import write_json
from deformap.experiment.sessions import Session, downsample_session
from deformap.experiment.tasks import (
    CoVisibility,
    loopless_segments,
    select_pairs,
    separated_in_travel,
    view_overlaps,
)
from deformap.config import Config
from deformap.errors import ConfigError, InputError
from deformap.fingerprint import map_content_hash
from deformap.kinds import Scenario, names
from deformap.maps import Map
from deformap.odometry import exact_odometry, simulate_odometry

MANIFEST = "manifest.json"
SCENARIOS = names(Scenario)
"""The scenarios' names, in table order (:class:`deformap.kinds.Scenario`)."""

Describe = Callable[[NDArray[np.float64], int, np.random.Generator], NDArray[np.float32]]
"""Simulated appearance: (world poses (N, 3), season, rng) -> (N, D) float32 descriptors."""


@dataclass(frozen=True)
class BuildParams:
    """Parameters of the builder (metres, degrees) beside the matching :class:`Config`.

    ``covis_radius_m`` / ``covis_max_angle_deg`` are the ground-truth co-visibility rule used as the
    "image correspondence" while building (the loop rule and the view overlap).
    """

    pairs: int = 10
    """Task pairs kept per ordered session pair (the paper: 10)."""
    covis_radius_m: float = 10.0
    """Co-visible poses are closer than this (the match radius D)."""
    covis_max_angle_deg: float = 45.0
    """... and face directions less than this apart."""
    stride_m: float = 25.0
    """Candidate maps start every this many metres of travel."""
    min_length_m: float = 150.0
    """Shorter candidate maps are dropped (and so are maps with fewer than ``Config.pca_dim`` poses)."""
    max_length_m: float = 400.0
    """Candidate maps are cut at this length (keeps a task's pose graph small)."""
    max_shared_fraction: float = 0.5
    """Two chosen pairs may not both share more than this fraction of query and reference poses."""
    gps_windows: int = 4
    """nclt-gps: the log is split into this many equal time windows (sessions)."""

    def __post_init__(self) -> None:
        if not isinstance(self.pairs, int) or self.pairs < 1:
            raise ConfigError(f"build parameter 'pairs': must be a positive integer, got {self.pairs!r}")
        if not isinstance(self.gps_windows, int) or self.gps_windows < 2:
            raise ConfigError(f"build parameter 'gps_windows': must be an integer >= 2, got {self.gps_windows!r}")
        for name in ("covis_radius_m", "covis_max_angle_deg", "stride_m", "max_length_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"build parameter '{name}': must be positive, got {getattr(self, name)!r}")
        if not 0 <= self.min_length_m <= self.max_length_m:
            raise ConfigError(f"build parameter 'min_length_m': must be in [0, max_length_m], got {self.min_length_m!r}")
        if not 0 < self.max_shared_fraction <= 1:
            raise ConfigError(f"build parameter 'max_shared_fraction': must be in (0, 1], got {self.max_shared_fraction!r}")

    def covisibility(self) -> CoVisibility:
        return CoVisibility(radius_m=self.covis_radius_m, max_angle_rad=math.radians(self.covis_max_angle_deg))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class PlannedPair:
    """One chosen (query, reference) candidate pair: sessions, index ranges, view overlap (m)."""

    query_session: str
    reference_session: str
    query_range: tuple[int, int]
    reference_range: tuple[int, int]
    view_overlap_m: float


def plan_pairs(
    sessions: list[Session], config: Config, params: BuildParams, same_session: bool = False
) -> tuple[list[PlannedPair], dict[str, NDArray[np.int64]]]:
    """Choose the task pairs (pure computation, no I/O).

    For cross-session data every ordered pair of distinct sessions is considered; with
    ``same_session`` (KITTI: one drive per sequence) each session is paired with itself, the two maps
    being different passes (travel intervals more than ``loop_travel_m`` apart).

    Returns:
        the chosen pairs in a fixed order (session pair, then overlap), and each session's
        candidate segments.
    """
    covis = params.covisibility()
    segments = {}
    for s in sessions:
        segs = loopless_segments(s.ground_truth, covis, config.loop_travel_m, params.stride_m,
                                 params.min_length_m, params.max_length_m, run=s.run)
        # retrieval fits its PCA on the reference images, so a map needs at least pca_dim poses
        segments[s.name] = segs[segs[:, 1] - segs[:, 0] >= config.retrieval.pca_dim]
    by_name = {s.name: s for s in sessions}
    if same_session:
        combos = [(s.name, s.name) for s in sessions]
    else:
        combos = [(a.name, b.name) for a in sessions for b in sessions if a.name != b.name]
    planned: list[PlannedPair] = []
    for qname, rname in combos:
        qs, rs = segments[qname], segments[rname]
        if qs.shape[0] == 0 or rs.shape[0] == 0:
            continue
        qgt, rgt = by_name[qname].ground_truth, by_name[rname].ground_truth
        rtravel = se2.travel_distance(rgt)
        overlaps = view_overlaps(qs, rs, covis.pairs(qgt, rgt), rtravel)
        allowed = separated_in_travel(qs, rs, rtravel, config.loop_travel_m) if qname == rname else None
        for qi, ri, ov in select_pairs(qs, rs, overlaps, params.pairs, params.max_shared_fraction, allowed):
            planned.append(PlannedPair(qname, rname, (int(qs[qi, 0]), int(qs[qi, 1])),
                                       (int(rs[ri, 0]), int(rs[ri, 1])), ov))
    return planned, segments


def task_map(
    session: Session,
    index_range: tuple[int, int],
    name: str,
    odometry: tuple[NDArray[np.float64], NDArray[np.float64]],
    descriptors: NDArray[np.float32],
    metadata: dict[str, Any],
) -> Map:
    """A task map: the session's poses ``[start, stop)`` with the given odometry, dead-reckoned from
    the origin (its own frame), ground truth kept in the world frame."""
    start, stop = index_range
    odo, cov = odometry
    return Map.from_odometry(
        name, odo, cov, descriptors,
        ground_truth=session.ground_truth[start:stop],
        timestamps=None if session.timestamps is None else session.timestamps[start:stop],
        image_names=None if session.image_names is None else session.image_names[start:stop],
        metadata={"session": session.name, "start": start, "stop": stop, **metadata},
    )


def _descriptors(session: Session, index_range: tuple[int, int], season: int,
                 describe: Describe | None, rng: np.random.Generator) -> NDArray[np.float32]:
    start, stop = index_range
    if session.descriptors is not None:
        return session.descriptors[start:stop]
    if describe is None:
        raise InputError(f"session {session.name}: no descriptors and no appearance model to simulate them")
    return np.asarray(describe(session.ground_truth[start:stop], season, rng), dtype=np.float32)


def _rng(seed: int, pair_number: int, role: int) -> np.random.Generator:
    return np.random.default_rng([seed, pair_number, role])


def write_pair_maps(
    out_dir: Path,
    pair_id: str,
    pair_number: int,
    planned: PlannedPair,
    sessions: dict[str, Session],
    config: Config,
    seed: int,
    describe: Describe | None,
) -> tuple[dict[str, str], dict[str, str]]:
    """Write the three maps of one pair; returns their paths relative to ``out_dir`` and their
    content hashes (:func:`deformap.fingerprint.map_content_hash`), both keyed by role."""
    from deformap.io.map import write_map

    noise = config.odometry
    qs, rs = sessions[planned.query_session], sessions[planned.reference_session]
    q_gt = qs.ground_truth[planned.query_range[0]:planned.query_range[1]]
    r_gt = rs.ground_truth[planned.reference_range[0]:planned.reference_range[1]]
    # a pass paired with another pass of its own drive is rendered one season later
    r_season = rs.season + 1 if planned.query_session == planned.reference_session else rs.season
    q_desc = _descriptors(qs, planned.query_range, qs.season, describe, _rng(seed, pair_number, 0))
    r_desc = _descriptors(rs, planned.reference_range, r_season, describe, _rng(seed, pair_number, 1))
    maps = {
        "query": task_map(qs, planned.query_range, f"{pair_id}_query",
                          simulate_odometry(q_gt, noise, _rng(seed, pair_number, 2)), q_desc,
                          {"role": "query", "season": qs.season}),
        "reference_uncertain": task_map(rs, planned.reference_range, f"{pair_id}_reference_uncertain",
                                        simulate_odometry(r_gt, noise, _rng(seed, pair_number, 3)), r_desc,
                                        {"role": "reference", "scenario": Scenario.UNCERTAIN.value, "season": r_season}),
        "reference_precise": task_map(rs, planned.reference_range, f"{pair_id}_reference_precise",
                                      exact_odometry(r_gt), r_desc,
                                      {"role": "reference", "scenario": Scenario.PRECISE.value, "season": r_season}),
    }
    paths, hashes = {}, {}
    for key, m in maps.items():
        rel = f"maps/{pair_id}_{key}.npz"
        write_map(out_dir / rel, m, compress=True)
        paths[key], hashes[key] = rel, map_content_hash(m)
    return paths, hashes


def _id_part(name: str) -> str:
    """A session name as part of a task id (and its file names): other characters than letters,
    digits, '-' and '.' become '-'."""
    return "".join(c if c.isalnum() or c in "-." else "-" for c in name)


def build_tasks(
    out_dir: Path,
    sessions: list[Session],
    config: Config,
    params: BuildParams,
    seed: int,
    describe: Describe | None = None,
    same_session: bool = False,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Down-sample, plan and write every task; returns the task records and a summary of the build
    (sessions with pose counts after down-sampling, and per session pair: tasks, mean lengths and
    view overlaps)."""
    sessions = [downsample_session(s, config.pose_spacing_m) for s in sessions]
    by_name = {s.name: s for s in sessions}
    planned, segments = plan_pairs(sessions, config, params, same_session=same_session)
    records: list[dict[str, Any]] = []
    counters: dict[tuple[str, str], int] = {}
    for number, p in enumerate(planned):
        k = counters.get((p.query_session, p.reference_session), 0)
        counters[(p.query_session, p.reference_session)] = k + 1
        pair_id = f"q{_id_part(p.query_session)}_r{_id_part(p.reference_session)}_{k:02d}"
        paths, hashes = write_pair_maps(out_dir, pair_id, number, p, by_name, config, seed, describe)
        q_len = _length(by_name[p.query_session], p.query_range)
        r_len = _length(by_name[p.reference_session], p.reference_range)
        for scenario in SCENARIOS:
            records.append({
                "id": f"{pair_id}_{scenario}",
                "pair": pair_id,
                "query": paths["query"],
                "reference": paths[f"reference_{scenario}"],
                "scenario": scenario,
                "view_overlap_m": round(p.view_overlap_m, 3),
                "query_session": p.query_session,
                "reference_session": p.reference_session,
                "query_range": list(p.query_range),
                "reference_range": list(p.reference_range),
                "query_poses": p.query_range[1] - p.query_range[0],
                "reference_poses": p.reference_range[1] - p.reference_range[0],
                "query_length_m": round(q_len, 3),
                "reference_length_m": round(r_len, 3),
                # the maps' content hashes, taken from the maps written (record_map_hashes need not read them back)
                "query_sha256": hashes["query"],
                "reference_sha256": hashes[f"reference_{scenario}"],
            })
    summary = {
        "sessions": [
            {"name": s.name, "poses": len(s), "length_m": round(s.length_m(), 3), "season": s.season,
             "candidate_maps": int(segments[s.name].shape[0]),
             "descriptors": "given" if s.descriptors is not None else "simulated", **s.facts}
            for s in sessions
        ],
        "session_pairs": session_pair_summary(records),
    }
    return records, summary


def _length(session: Session, index_range: tuple[int, int]) -> float:
    return float(se2.travel_distance(session.ground_truth[index_range[0]:index_range[1]])[-1])


def session_pair_summary(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per ordered session pair: number of tasks (pairs), mean query/reference length and overlap (m)."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        if r.get("scenario", Scenario.UNCERTAIN) != Scenario.UNCERTAIN:
            continue
        groups.setdefault((str(r.get("query_session")), str(r.get("reference_session"))), []).append(r)
    out = []
    for (q, ref), rs in groups.items():
        out.append({
            "query": q, "reference": ref, "tasks": len(rs),
            "mean_query_length_m": round(float(np.mean([r.get("query_length_m", np.nan) for r in rs])), 1),
            "mean_reference_length_m": round(float(np.mean([r.get("reference_length_m", np.nan) for r in rs])), 1),
            "mean_view_overlap_m": round(float(np.mean([r["view_overlap_m"] for r in rs])), 1),
            "mean_query_poses": round(float(np.mean([r.get("query_poses", np.nan) for r in rs])), 1),
            "mean_reference_poses": round(float(np.mean([r.get("reference_poses", np.nan) for r in rs])), 1),
        })
    return out


def simulated_appearance(seed: int) -> Describe:
    """The synthetic appearance model (procedural, valid anywhere in the plane) as a ``Describe``."""
    from deformap.synthetic.appearance import AppearanceModel, AppearanceParams

    model = AppearanceModel(AppearanceParams(), seed)

    def describe(poses: NDArray[np.float64], season: int, rng: np.random.Generator) -> NDArray[np.float32]:
        return model.describe(poses, season, rng)

    return describe


def build_benchmark(
    out_dir: str | Path,
    data: str = "synthetic",
    config: Config | None = None,
    params: BuildParams | None = None,
    seed: int = 0,
    data_dir: str | Path | None = None,
    descriptor_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Build a benchmark into ``out_dir`` and write ``out_dir/manifest.json``; returns the manifest.

    Args:
        data: a registered data source (:func:`deformap.experiment.sources.data_source_names`:
            "synthetic", "nclt-gps", "kitti", "nordland", "nclt", ...).
        data_dir: the source's data folder (default: see :mod:`deformap.experiment.sources`).
        descriptor_dir: real descriptor files, for a source that accepts them (nclt).
        seed: seeds the world (synthetic), the appearance and the odometry noise.
    """
    from deformap.experiment.sources import LoadedSessions, SourceRequest, get_data_source, source_folder

    config = config or Config()
    params = params or BuildParams()
    out = Path(out_dir)
    source = get_data_source(data)
    if descriptor_dir is not None and not source.accepts_descriptors:
        raise InputError(f"--descriptors: the {data} data source takes no descriptor files")
    folder = source_folder(source, data_dir)
    if folder is not None and not folder.is_dir():  # name the folder, not a file pattern inside it
        how = "given as --data-dir" if data_dir is not None else f"the {source.folder} folder of the data folder"
        raise InputError(f"--data {data}: no such folder {folder} ({how})")
    request = SourceRequest(out=out, config=config, pairs=params.pairs, gps_windows=params.gps_windows, seed=seed,
                            folder=folder, descriptor_dir=None if descriptor_dir is None else Path(descriptor_dir))
    facts: dict[str, Any] = {"name": data}
    if folder is not None:
        facts["data_dir"] = folder.name
    loaded = source.load(request)
    if isinstance(loaded, LoadedSessions):
        facts.update(loaded.facts)
        sessions = loaded.sessions
        describe = None if all(s.descriptors is not None for s in sessions) else simulated_appearance(seed)
        records, summary = build_tasks(out, sessions, config, params, seed, describe, loaded.same_session)
    else:
        records = loaded.records
        summary = {**loaded.summary, "session_pairs": session_pair_summary(records)}
    if not records:
        raise InputError(f"{data}: no task with a positive view overlap was found")
    from deformap.experiment.provenance import record_map_hashes

    records = record_map_hashes(out, records)  # resume is keyed on the maps' content
    manifest = {
        "format": "deformap-bench",
        "version": 1,
        "seed": seed,
        "config": config.to_dict(),
        "data": data,
        "build": params.to_dict(),
        "source": facts,
        "covisibility_rule": (
            f"two poses see the same place iff closer than {params.covis_radius_m} m in ground truth "
            f"and facing directions less than {params.covis_max_angle_deg} deg apart"
        ),
        **summary,
        "tasks": records,
    }
    write_json(out / MANIFEST, manifest)
    return manifest


def load_manifest(bench_dir: str | Path) -> dict[str, Any]:
    """Read ``bench_dir/manifest.json`` (InputError naming the file when missing or invalid)."""
    import json

    path = Path(bench_dir) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no manifest (build the benchmark first with --build)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or not isinstance(manifest.get("tasks"), list):
        raise InputError(f"{path}: field 'tasks': missing or not a list")
    for k, t in enumerate(manifest["tasks"]):
        for key in ("id", "query", "reference", "scenario"):
            if key not in t:
                raise InputError(f"{path}: tasks[{k}]: field '{key}' missing")
        if t["scenario"] not in SCENARIOS:
            raise InputError(f"{path}: tasks[{k}]: field 'scenario': expected one of {SCENARIOS}, got {t['scenario']!r}")
    return manifest
