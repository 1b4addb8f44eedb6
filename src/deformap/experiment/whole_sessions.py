"""The whole-session benchmark (SPEC section 11, ``deformap bench --build DIR --data sessions``): every
ordered pair of whole sessions, matched by the pipeline ``deformap match`` runs
(:func:`deformap.matching.match`), judged by :mod:`deformap.session_evaluation`.

Build (:func:`build_sessions_benchmark`): the pairs come from

- a synthetic world with extra sessions (``deformap world --seed S --sessions N``: the four built-in
  sessions 01, 03, 08, 11 of about 2.5 km, then shorter extra ones s04, s05, ...), every ordered
  pair of its sessions, so that some pairs share no street; the maps are the world's own (its
  noisy odometry and descriptors);
- real geometry, where its data folder is found (:mod:`deformap.experiment.sources`): each KITTI
  sequence with revisits split into two passes at its first revisit (pass ``a``: frames before the
  first pose co-visible with a pose more than ``loop_travel_m`` of travel earlier; pass ``b``: the
  rest), both ordered pairs; and Nordland's whole winter and summer traverses (frames 17-3561 on
  the track geometry of :mod:`deformap.experiment.nordland`, drawn from the seed), both ordered
  pairs. KITTI descriptors are simulated (its images are not in the data), pass ``b`` one season
  later; Nordland's are the patch-normalised thumbnails. Odometry: the config's noise model, drawn
  from generators seeded by ``(seed, source, role)``.

Layout of ``DIR``: ``manifest.json`` (``{"format": "deformap-sessions", "seed", "config", "data":
"sessions", "build", "sessions": [...], "pairs": [...], "skipped": [...]}``), ``maps/<session>.npz``,
after a run ``pairs/<id>.json`` (one per pair, written atomically as it finishes),
``results.json`` and ``report.md``.

Run (:func:`run_sessions_benchmark`), per pair and method: the verdict (:func:`deformap.session_evaluation.match_verdict`)
and its truth, P@1 and F@1 of the rank-1 hypothesis, the seeds the method tried (its own where
it records them, robust's from along the whole query; else the retrieval's): how many, how many
true (within D in ground truth), and ``seed_recall``: 1 when at least one is true; the ATE of each
map aligned alone (dead reckoning, after = the rank-1 merged map of a "match", and, once per pair,
the shape ceiling and the F@1 and P@1 of its merged map), and the wall seconds of the match.
``resume`` keeps every pair file computed for the same pair record, config and seed, and adds
only the methods it lacks.

Summary per method (:func:`summarize`): mean F@1 over the pairs that share a street (a "no match"
counts 0), beside the mean F@1 of their shape ceilings and the ratio of the two (over the pairs
that have a ceiling: the F@1 correct loops at every co-visible place give,
:mod:`deformap.session_evaluation`), wrong matches (and how many of them, on a shared street,
have a shape ceiling whose own P@1 is below 0.5 too), missed matches, the pairs sharing no street
that said "no match", seed recall
over the pairs sharing a street, and over the matched pairs with a ceiling the mean ATE per map
(dead reckoning, after, ceiling; metres), the maps made worse than their dead reckoning by more
than 1 m, and those worse than both their dead reckoning and their ceiling by more than 1 m (what
correct loops would not have done).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deformap import scoring
from deformap.atomic import write_json, write_text
from deformap.config import Config
from deformap.errors import InputError
from deformap.maps import Map
from deformap.session_evaluation import (
    MATCH,
    NO_MATCH,
    PARTIAL,
    SHARES_A_STREET,
    SHARES_NO_STREET,
    WRONG_P_AT_1,
    aligned_alone,
    judge_verdict,
    made_worse,
    map_shape_errors,
    match_verdict,
    street_sharing,
)

FORMAT = "deformap-sessions"
DATA = "sessions"
MANIFEST = "manifest.json"
PAIRS_DIR = "pairs"


@dataclass(frozen=True)
class SessionBenchParams:
    """What the whole-session benchmark is built from.

    Attributes:
        sessions: sessions of the synthetic world (at least 4: the built-in four, then extra ones).
        real_geometry: add the KITTI pass pairs and the Nordland traverse pairs where their data
            folders are found.
        kitti_sequences: the KITTI sequences to split into passes (those with revisits).
        min_pass_poses: a KITTI pass shorter than this (poses at 1 m) is not used.
    """

    sessions: int = 4
    real_geometry: bool = True
    kitti_sequences: tuple[str, ...] = ("00", "02", "05", "06", "09")
    min_pass_poses: int = 200

    def __post_init__(self) -> None:
        if not isinstance(self.sessions, int) or self.sessions < 4:
            raise InputError(f"--sessions: must be an integer of at least 4, got {self.sessions!r}")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["kitti_sequences"] = list(self.kitti_sequences)
        return out


# -- build -------------------------------------------------------------------------------------


def _rng(seed: int, source: int, role: int) -> np.random.Generator:
    return np.random.default_rng([seed, 7919, source, role])


def world_sessions(seed: int, sessions: int) -> dict[str, Map]:
    """The synthetic world's session maps (``deformap world --seed seed --sessions sessions``)."""
    from deformap.synthetic.routes import ExtraRouteParams
    from deformap.synthetic.world import WorldConfig, build_world

    defaults = WorldConfig()
    config = defaults.replace(extra_routes=ExtraRouteParams(count=sessions - len(defaults.routes.names)))
    return dict(build_world(config, seed).sessions)


def kitti_passes(folder: Path, config: Config, seed: int, params: SessionBenchParams
                 ) -> tuple[dict[str, Map], list[str]]:
    """Two passes per KITTI sequence with revisits (module docstring); the maps and why any
    sequence was left out."""
    from deformap.experiment.build import BuildParams, simulated_appearance
    from deformap.experiment.sessions import downsample_session, kitti_sessions
    from deformap.experiment.tasks import first_loop_partner
    from deformap.odometry import simulate_odometry

    describe = simulated_appearance(seed)
    covis = BuildParams().covisibility()
    noise = config.odometry
    maps: dict[str, Map] = {}
    skipped: list[str] = []
    for number, seq in enumerate(params.kitti_sequences):
        session = downsample_session(kitti_sessions(folder, (seq,))[0], config.pose_spacing_m)
        gt = session.ground_truth
        split = int(first_loop_partner(gt, covis, config.loop_travel_m).min())
        if min(split, gt.shape[0] - split) < params.min_pass_poses:
            skipped.append(f"kitti {seq}: passes of {split} and {gt.shape[0] - split} poses (fewer than "
                           f"{params.min_pass_poses})")
            continue
        for role, (a, b) in enumerate(((0, split), (split, gt.shape[0]))):
            name = f"kitti{seq}{'ab'[role]}"
            odo, cov = simulate_odometry(gt[a:b], noise, _rng(seed, 100 + number, role))
            desc = np.asarray(describe(gt[a:b], role, _rng(seed, 100 + number, 10 + role)), dtype=np.float32)
            maps[name] = Map.from_odometry(name, odo, cov, desc, ground_truth=gt[a:b], metadata={
                "source": "kitti", "sequence": seq, "pass": "ab"[role], "start": a, "stop": b, "season": role})
    return maps, skipped


def nordland_traverses(folder: Path, config: Config, seed: int) -> dict[str, Map]:
    """Nordland's whole winter and summer traverses on the seed's track geometry (module docstring)."""
    from deformap.experiment import nordland
    from deformap.features.patchnorm import PatchNormSpec, patchnorm_descriptors
    from deformap.io.nordland import read_nordland
    from deformap.odometry import simulate_odometry

    data = read_nordland(folder)
    spacing = float(config.extra.get("nordland_frame_spacing_m", nordland.DEFAULT_FRAME_SPACING_M))
    truth = nordland.track_geometry(data.summer.shape[0], spacing, np.random.default_rng(seed))
    a, b = nordland.FIRST_FRAME, nordland.END_FRAME
    spec = PatchNormSpec()
    maps = {}
    for role, (season, images) in enumerate(((nordland.QUERY_SEASON, data.winter),
                                             (nordland.REFERENCE_SEASON, data.summer))):
        desc = patchnorm_descriptors(images[a:b], spec)
        odo, cov = simulate_odometry(truth[a:b], config.odometry, _rng(seed, 200, role))
        name = f"nordland-{season}"
        maps[name] = Map.from_odometry(
            name, odo, cov, desc, ground_truth=truth[a:b],
            image_names=tuple(f"{season}/images-{int(f):05d}.png" for f in data.frames[a:b]),
            metadata={"source": "nordland", "season": season, "frame_index_start": a, "frame_index_stop": b,
                      "frame_spacing_m": spacing, "descriptor": spec.record()})
    return maps


def build_sessions_benchmark(out_dir: str | Path, config: Config | None = None,
                             params: SessionBenchParams | None = None, seed: int = 0,
                             on_note: Callable[[str], None] | None = None,
                             world: Mapping[str, Map] | None = None) -> dict[str, Any]:
    """Write the session maps and ``manifest.json`` of a whole-session benchmark (module docstring).

    ``world``: the synthetic sessions to pair (maps with ground truth in one world frame); default
    :func:`world_sessions` of ``seed`` and ``params.sessions``. ``on_note`` hears what was left out."""
    from deformap.experiment.sources import get_data_source, source_folder
    from deformap.fingerprint import map_content_hash
    from deformap.io.map import write_map

    config = config or Config()
    params = params or SessionBenchParams()
    out = Path(out_dir)
    groups: list[tuple[str, dict[str, Map]]] = [
        ("world", dict(world) if world is not None else world_sessions(seed, params.sessions))]
    skipped: list[str] = []
    if params.real_geometry:
        for source, load in (("kitti", lambda f: kitti_passes(f, config, seed, params)),
                             ("nordland", lambda f: (nordland_traverses(f, config, seed), []))):
            try:
                folder = source_folder(get_data_source(source))
                if folder is None or not folder.is_dir():
                    raise InputError(f"no {source} data folder ({folder})")
                maps, why = load(folder)
            except InputError as exc:
                maps, why = {}, [f"{source}: {exc}"]
            skipped += why
            # pairs only within a drive (KITTI sequences have unrelated frames) or a railway
            for key in sorted({str(m.metadata.get("sequence", "")) for m in maps.values()}):
                group = {n: m for n, m in maps.items() if str(m.metadata.get("sequence", "")) == key}
                groups.append((f"{source}{key}", group))
    for note in skipped:
        if on_note is not None:
            on_note(f"left out: {note}")
    sessions, pairs = [], []
    for group, maps in groups:
        for name, m in maps.items():
            rel = f"maps/{name}.npz"
            write_map(out / rel, m, compress=True)
            sessions.append({"name": name, "group": group, "file": rel, "poses": len(m),
                             "length_m": round(m.length_m(), 3), "sha256": map_content_hash(m)})
        by_name = {s["name"]: s for s in sessions}
        for qn, qm in maps.items():
            for rn, rm in maps.items():
                if qn == rn:
                    continue
                street = street_sharing(qm.ground_truth, rm.ground_truth, config.match_radius_m)
                pairs.append({"id": f"{group}_q{qn}_r{rn}", "group": group, "query_session": qn,
                              "reference_session": rn, "query": by_name[qn]["file"], "reference": by_name[rn]["file"],
                              "query_sha256": by_name[qn]["sha256"], "reference_sha256": by_name[rn]["sha256"],
                              "street": street.kind, "shared_street_m": round(street.shared_m, 3)})
    manifest = {"format": FORMAT, "version": 1, "seed": seed, "config": config.to_dict(), "data": DATA,
                "build": params.to_dict(), "sessions": sessions, "pairs": pairs, "skipped": skipped,
                "street_rule": "a query pose sees the reference when a reference pose lies within D facing the same "
                               "way (headings < 45 deg apart) in ground truth; shares a street: >= 100 m of the "
                               "query's travel sees it; shares no street: no pose does; partial: in between"}
    write_json(out / MANIFEST, manifest)
    return manifest


def is_sessions_benchmark(bench_dir: str | Path) -> bool:
    """Whether ``bench_dir/manifest.json`` is a whole-session benchmark's (False when absent)."""
    try:
        return json.loads((Path(bench_dir) / MANIFEST).read_text()).get("format") == FORMAT
    except (OSError, ValueError, AttributeError):
        return False


def load_sessions_manifest(bench_dir: str | Path) -> dict[str, Any]:
    path = Path(bench_dir) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no manifest (build the benchmark first with --build)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or not isinstance(manifest.get("pairs"), list):
        raise InputError(f"{path}: not a whole-session benchmark manifest (field 'format' is not {FORMAT!r})")
    return manifest


# -- run ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PairInput:
    """One pair to judge, self-contained and picklable (maps in memory)."""

    id: str
    query: Map
    reference: Map
    config: Config
    methods: tuple[str, ...]
    record: Mapping[str, Any] = field(default_factory=dict)
    seed: int | None = None
    with_ceiling: bool = True


def method_entry(query: Map, reference: Map, method: str, config: Config, street: str) -> dict[str, Any]:
    """One method on one pair: :func:`deformap.matching.match`, then its verdict, quality, seeds,
    map shape and seconds (module docstring)."""
    from deformap.assessment import ranked_qualities
    from deformap.matching import match

    started = time.perf_counter()
    outcome = match(query, reference, method, config)
    seconds = time.perf_counter() - started
    verdict = match_verdict(outcome)
    ranked = outcome.ranked
    qualities = ranked_qualities(query, reference, ranked[:1], config)
    top = ranked[0] if len(ranked) else None
    p1 = qualities[0].precision if qualities else None
    f1 = qualities[0].f_measure if qualities else 0.0
    judged = judge_verdict(verdict, street, p1)
    # The seeds the method grew hypotheses from (robust's come from along the whole query), or,
    # for a method that does not record them, the retrieval's.
    tried = getattr(ranked, "seeds", None)
    seeds = np.asarray(tried if tried is not None and len(tried) else outcome.retrieval.seeds,
                       dtype=np.int64).reshape(-1, 2)
    true_seeds = int(scoring.consistent(query.ground_truth, reference.ground_truth, seeds, config.match_radius_m).sum())
    after = None
    if verdict == MATCH and top is not None and top.merged_query is not None and top.merged_reference is not None:
        after = aligned_alone(top.merged_query, top.merged_reference, query.ground_truth, reference.ground_truth)
    return {
        "verdict": verdict, "verdict_truth": judged.to_dict(),
        "confidence": None if outcome.verdict is None else float(outcome.verdict.confidence),
        "reason": None if outcome.verdict is None else outcome.verdict.reason,
        "f_at_1": f1 if verdict == MATCH else 0.0, "f_at_1_top": f1, "p_at_1": p1,
        "hypotheses": len(ranked), "loops": None if top is None else int(np.asarray(top.constraints).reshape(-1, 2).shape[0]),
        "seeds": int(seeds.shape[0]), "true_seeds": true_seeds, "seed_recall": 1.0 if true_seeds else 0.0,
        "ate_after_m": after, "seconds": seconds,
    }


def judge_pair(pair: PairInput) -> dict[str, Any]:
    """Every method of ``pair.methods`` on one pair, and the pair's dead reckoning and shape ceiling."""
    q, r, config = pair.query, pair.reference, pair.config
    if q.ground_truth is None or r.ground_truth is None:
        raise InputError(f"pair {pair.id}: both maps need ground truth")
    street = str(pair.record.get("street") or street_sharing(q.ground_truth, r.ground_truth, config.match_radius_m).kind)
    shape = map_shape_errors(q, r, config, with_ceiling=pair.with_ceiling)
    out: dict[str, Any] = {"id": pair.id, "pair": dict(pair.record), "seed": pair.seed, "config": config.to_dict(),
                           "street": street, "ate_dead_reckoning_m": shape.dead_reckoning,
                           "methods": {m: method_entry(q, r, m, config, street) for m in pair.methods}}
    if pair.with_ceiling:
        out["ate_ceiling_m"] = shape.ceiling
        out["f_at_1_ceiling"] = shape.ceiling_f_at_1
        out["p_at_1_ceiling"] = shape.ceiling_p_at_1
    return out


def pair_file(bench_dir: Path, pair_id: str) -> Path:
    return Path(bench_dir) / PAIRS_DIR / f"{pair_id}.json"


def stored_pair(bench_dir: Path, record: Mapping[str, Any], config: Config, seed: int) -> dict[str, Any] | None:
    """A pair's result on disk computed for exactly this record (maps' hashes included), config and seed."""
    try:
        result = json.loads(pair_file(bench_dir, str(record["id"])).read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if (isinstance(result, dict) and result.get("pair") == dict(record) and result.get("config") == config.to_dict()
            and result.get("seed") == seed and isinstance(result.get("methods"), dict) and "ate_ceiling_m" in result):
        return result
    return None


def run_sessions_benchmark(bench_dir: str | Path, jobs: int | None = None, resume: bool = False,
                           methods: Sequence[str] | None = None,
                           on_start: Callable[[int, int], None] | None = None,
                           on_done: Callable[[str], None] | None = None) -> dict[str, list[str]]:
    """Judge every pair of ``bench_dir/manifest.json`` with every method (or ``methods``); with
    ``resume``, keep finished pair files and add only the methods they lack. Returns the ids
    ``{"computed": [...], "kept": [...]}``."""
    from deformap.experiment.runner import run_tasks
    from deformap.scheduling import InlineExecutor, process_executor
    from deformap.io.map import read_map
    from deformap.methods import get_method, method_names

    methods = method_names() if methods is None else tuple(get_method(m).name for m in methods)
    bench = Path(bench_dir)
    manifest = load_sessions_manifest(bench)
    config = Config.from_dict(manifest.get("config", {}))
    seed = int(manifest.get("seed", 0))
    todo: list[tuple[dict[str, Any], tuple[str, ...], dict[str, Any] | None]] = []
    kept: list[str] = []
    for record in manifest["pairs"]:
        stored = stored_pair(bench, record, config, seed) if resume else None
        missing = tuple(m for m in methods if stored is None or m not in stored["methods"])
        if missing:
            todo.append((record, missing, stored))
        else:
            kept.append(record["id"])
    if on_start is not None:
        on_start(len(todo), len(kept))
    computed: list[str] = []
    if not todo:
        return {"computed": computed, "kept": kept}
    old = {str(rec["id"]): stored for rec, _, stored in todo if stored is not None}

    def inputs() -> Iterator[PairInput]:
        for record, missing, stored in todo:
            q, r = read_map(bench / record["query"]), read_map(bench / record["reference"])
            yield PairInput(str(record["id"]), q, r, config, missing, record, seed, with_ceiling=stored is None)

    pool = process_executor(jobs, len(todo))
    in_flight = 1 if isinstance(pool, InlineExecutor) else 2 * (jobs or os.cpu_count() or 1)
    try:
        for result in run_tasks(inputs(), pool, in_flight=in_flight, judge_fn=judge_pair):
            before = old.get(result["id"])
            if before is not None:  # --resume with methods added: keep the others' entries and the ceiling
                result = {**before, "methods": {**before["methods"], **result["methods"]}}
            write_json(pair_file(bench, result["id"]), result)
            computed.append(result["id"])
            if on_done is not None:
                on_done(result["id"])
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return {"computed": computed, "kept": kept}


# -- summary and report --------------------------------------------------------------------------


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def summarize(results: Sequence[Mapping[str, Any]], method: str) -> dict[str, Any]:
    """One method's summary over pair results (module docstring; pairs without the method skipped)."""
    rows = [r for r in results if method in r["methods"]]
    entries = [r["methods"][method] for r in rows]
    shared = [e for r, e in zip(rows, entries) if r["street"] == SHARES_A_STREET]
    strangers = [e for r, e in zip(rows, entries) if r["street"] == SHARES_NO_STREET]
    dead, after, ceiling = [], [], []
    worse = worse_than_both = 0
    for r, e in zip(rows, entries):
        if e["ate_after_m"] is None or not r.get("ate_ceiling_m"):
            continue
        for role in ("query", "reference"):
            dead.append(r["ate_dead_reckoning_m"][role])
            after.append(e["ate_after_m"][role])
            ceiling.append(r["ate_ceiling_m"][role])
            # Correct loops alone can leave a map worse than its dead reckoning (docs/sessions.md,
            # "the shape ceiling over redrawn odometry"): what the matcher answers for is the rest.
            than_dead, than_both = made_worse(after[-1], dead[-1], ceiling[-1])
            worse += than_dead
            worse_than_both += than_both
    mean_after, mean_dead, mean_ceiling = _mean(after), _mean(dead), _mean(ceiling)
    # F@1 against the F@1 of the shape ceiling's map, over the sharing pairs that have one.
    with_f_ceiling = [(e["f_at_1"], r["f_at_1_ceiling"]) for r, e in zip(rows, entries)
                      if r["street"] == SHARES_A_STREET and r.get("f_at_1_ceiling") is not None]
    f_mean = _mean([f for f, _ in with_f_ceiling])
    f_ceiling = _mean([c for _, c in with_f_ceiling])
    return {
        "pairs": len(rows),
        "pairs_sharing_a_street": len(shared),
        "pairs_sharing_no_street": len(strangers),
        "pairs_partial": sum(r["street"] == PARTIAL for r in rows),
        "matches": sum(e["verdict"] == MATCH for e in entries),
        "mean_f_at_1_shared": _mean([e["f_at_1"] for e in shared]),
        "mean_f_at_1_ceiling_shared": f_ceiling,
        "f_at_1_over_ceiling": None if not f_ceiling or f_mean is None else f_mean / f_ceiling,
        "wrong_matches": sum(bool(e["verdict_truth"]["wrong_match"]) for e in entries),
        # Of them, those on a shared street whose shape ceiling's own map has P@1 < 0.5 too: the
        # rule "P@1 < 0.5", not the loops, makes them wrong (docs/verdict.md).
        "wrong_matches_ceiling_p_below_half": sum(
            bool(e["verdict_truth"]["wrong_match"]) and r["street"] == SHARES_A_STREET
            and r.get("p_at_1_ceiling") is not None and r["p_at_1_ceiling"] < WRONG_P_AT_1
            for r, e in zip(rows, entries)),
        "missed_matches": sum(bool(e["verdict_truth"]["missed_match"]) for e in entries),
        "no_street_said_no_match": sum(e["verdict"] == NO_MATCH for e in strangers),
        "seed_recall_shared": _mean([e["seed_recall"] for e in shared]),
        "maps_judged_for_shape": len(after),
        "mean_ate_dead_reckoning_m": mean_dead,
        "mean_ate_after_m": mean_after,
        "mean_ate_ceiling_m": mean_ceiling,
        "after_over_dead_reckoning": None if not mean_dead or mean_after is None else mean_after / mean_dead,
        "after_over_ceiling": None if not mean_ceiling or mean_after is None else mean_after / mean_ceiling,
        "maps_worse_than_dead_reckoning_by_1m": worse,
        "maps_worse_than_dead_reckoning_and_ceiling_by_1m": worse_than_both,
        "median_seconds": float(np.median([e["seconds"] for e in entries])) if entries else None,
    }


def family(result: Mapping[str, Any]) -> str:
    """The source a pair comes from: "world", "kitti" or "nordland" (its group less the sequence)."""
    return str(result["pair"].get("group", "world")).rstrip("0123456789")


def summaries_by_family(results: Sequence[Mapping[str, Any]], methods: Sequence[str]
                        ) -> dict[str, dict[str, dict[str, Any]]]:
    """``{family: {method: summary}}`` for each source family present (:func:`family`), in the
    order world, kitti, nordland; the synthetic world's pairs are what the acceptance reads."""
    present = [f for f in ("world", "kitti", "nordland") if any(family(r) == f for r in results)]
    present += sorted({family(r) for r in results} - set(present))
    return {f: {m: summarize([r for r in results if family(r) == f], m) for m in methods} for f in present}


def load_pair_results(bench_dir: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The manifest and every pair's result in manifest order (a missing one is bad input)."""
    bench = Path(bench_dir)
    manifest = load_sessions_manifest(bench)
    results, missing = [], []
    for record in manifest["pairs"]:
        try:
            results.append(json.loads(pair_file(bench, record["id"]).read_text()))
        except FileNotFoundError:
            missing.append(record["id"])
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{pair_file(bench, record['id'])}: not a pair result ({exc}); recompute it with "
                             f"`deformap bench --run {bench} --resume`") from None
    if missing:
        raise InputError(f"{bench}: {len(missing)} pair result(s) missing, e.g. {missing[0]} (run with --run --resume)")
    return manifest, results


def _f(v: Any, spec: str = ".3f") -> str:
    return "-" if v is None else format(v, spec)


def report_markdown(manifest: Mapping[str, Any], results: Sequence[Mapping[str, Any]],
                    summaries: Mapping[str, Mapping[str, Any]],
                    by_family: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None) -> str:
    """The whole-session report: one summary row per method (all pairs, then per source family),
    then per method one row per pair."""
    groups = sorted({r["pair"].get("group", "world") for r in results})
    lines = [f"# Whole-session benchmark (seed {manifest.get('seed')})", "",
             f"{len(results)} ordered pairs of whole sessions ({', '.join(groups)}), each matched by "
             "`deformap match`'s pipeline with every method. Street sharing from ground truth: "
             f"{manifest.get('street_rule', '')}. A wrong match: a \"match\" whose rank-1 hypothesis has P@1 "
             "< 0.5, or any \"match\" between sessions sharing no street; a missed match: \"no match\" between "
             "sessions sharing a street; in brackets the wrong matches whose shape ceiling's own map (below) "
             "has P@1 < 0.5 as well. ATE: each map aligned alone onto its own ground truth (metres), over the "
             "maps of matched pairs: dead reckoning, after (rank-1 merged), ceiling (the merged pose graph solved "
             "with a loop from every query pose to its nearest reference pose within D facing the same way, in "
             "ground truth). F@1 ceiling: the F of that ceiling's merged map, over the pairs sharing a street "
             "(a forward camera sees a street only in the direction it is driven; ground truth also counts the "
             "poses of streets driven the other way).", ""]
    if manifest.get("skipped"):
        lines += ["Left out: " + "; ".join(manifest["skipped"]) + ".", ""]
    head = ["method", "mean F@1 (sharing)", "F@1 ceiling", "F@1 / ceiling", "wrong (ceiling P@1 < .5 too)", "missed", "no street: no match", "seed recall",
            "ATE dead reckoning", "ATE after", "ATE ceiling", "after / ceiling", "maps worse by > 1 m",
            "worse than dead reckoning and ceiling by > 1 m", "median s"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rows = [(m, s) for m, s in summaries.items()]
    if by_family and len(by_family) > 1:
        rows += [(f"{m} ({fam})", s) for fam, per in by_family.items() for m, s in per.items()]
    for m, s in rows:
        lines.append(f"| {m} | {_f(s['mean_f_at_1_shared'])} ({s['pairs_sharing_a_street']} pairs) | "
                     f"{_f(s.get('mean_f_at_1_ceiling_shared'))} | {_f(s.get('f_at_1_over_ceiling'), '.2f')} | "
                     f"{s['wrong_matches']} ({_f(s.get('wrong_matches_ceiling_p_below_half'), 'd')}) | "
                     f"{s['missed_matches']} | {s['no_street_said_no_match']} of "
                     f"{s['pairs_sharing_no_street']} | {_f(s['seed_recall_shared'], '.2f')} | "
                     f"{_f(s['mean_ate_dead_reckoning_m'], '.1f')} | {_f(s['mean_ate_after_m'], '.1f')} | "
                     f"{_f(s['mean_ate_ceiling_m'], '.1f')} | {_f(s['after_over_ceiling'], '.2f')} | "
                     f"{s['maps_worse_than_dead_reckoning_by_1m']} of {s['maps_judged_for_shape']} | "
                     f"{s['maps_worse_than_dead_reckoning_and_ceiling_by_1m']} of {s['maps_judged_for_shape']} | "
                     f"{_f(s['median_seconds'], '.1f')} |")
    lines.append("")
    for m in summaries:
        lines += [f"## {m}", "", "| pair | street (m) | verdict | right | P@1 | F@1 | F@1 ceiling | seeds (true) | "
                  "ATE query: dead reck. / after / ceiling | ATE reference: dead reck. / after / ceiling | s |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in results:
            e = r["methods"].get(m)
            if e is None:
                continue
            ceil = r.get("ate_ceiling_m") or {}
            after = e["ate_after_m"] or {}
            cells = []
            for role in ("query", "reference"):
                cells.append(f"{_f(r['ate_dead_reckoning_m'][role], '.1f')} / {_f(after.get(role), '.1f')} / "
                             f"{_f(ceil.get(role), '.1f')}")
            right = e["verdict_truth"]["right"]
            lines.append(f"| {r['pair']['query_session']} -> {r['pair']['reference_session']} | {r['street']} "
                         f"({r['pair'].get('shared_street_m', 0):.0f}) | {e['verdict']} | "
                         f"{'-' if right is None else ('yes' if right else 'NO')} | {_f(e['p_at_1'], '.2f')} | "
                         f"{_f(e['f_at_1_top'], '.2f')} | {_f(r.get('f_at_1_ceiling'), '.2f')} | "
                         f"{e['seeds']} ({e['true_seeds']}) | {cells[0]} | {cells[1]} | "
                         f"{e['seconds']:.1f} |")
        lines.append("")
    return "\n".join(lines)


def write_sessions_report(bench_dir: str | Path) -> dict[str, Any]:
    """``DIR/results.json`` (``{"data", "seed", "config", "pairs", "methods": {m: summary}, "by_family":
    {family: {m: summary}}, "per_pair"}``)
    and ``DIR/report.md`` of a finished run; returns the results payload."""
    from deformap.experiment.report import result_methods

    bench = Path(bench_dir)
    manifest, results = load_pair_results(bench)
    methods = result_methods(results)
    summaries = {m: summarize(results, m) for m in methods}
    by_family = summaries_by_family(results, methods)
    payload = {"data": DATA, "format": FORMAT, "seed": manifest.get("seed"), "config": manifest.get("config"),
               "pairs": len(results), "skipped": manifest.get("skipped", []), "methods": summaries,
               "by_family": by_family,
               "per_pair": [{"id": r["id"], "street": r["street"], "shared_street_m": r["pair"].get("shared_street_m"),
                             "ate_dead_reckoning_m": r["ate_dead_reckoning_m"], "ate_ceiling_m": r.get("ate_ceiling_m"),
                             "f_at_1_ceiling": r.get("f_at_1_ceiling"), "p_at_1_ceiling": r.get("p_at_1_ceiling"),
                             "methods": r["methods"]} for r in results]}
    write_json(bench / "results.json", payload)
    write_text(bench / "report.md", report_markdown(manifest, results, summaries, by_family))
    return payload
