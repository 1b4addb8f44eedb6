"""The one parameter object of the matching pipeline, with the paper's defaults (docs/design.md, "Parameters").

Every JSON output records ``Config.to_dict()`` so a result can be reproduced exactly.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from deformap.config_checks import check_field_types, tuple_fields
from deformap.errors import ConfigError
from deformap.kinds import Handover, Optimizer, Solver, names
from deformap.odometry import OdometryNoise
from deformap.whole_params import WholeSessionParams, WholeSessionParamsError

RETRIEVAL_FRONT_ENDS: tuple[str, ...] = ("paper", "exact", "ann", "multihash", "sequence")
"""Names of the retrieval front-ends (``Config.retrieval``). Each has one module in
``deformap.retrieval`` registered under that name (docs/retrieval.md); a test checks that the
registry and this list agree. Kept here because the config layer must not import retrieval."""


@dataclass(frozen=True)
class Config:
    """Parameters of retrieval, re-ranking and evaluation.

    Distances are in metres, angles in radians. Defaults are the paper's values.
    """

    pca_dim: int = 128
    """PCA dimensions, fitted on the reference descriptors."""
    code_bits: int = 20
    """Length of the binary code per image."""
    hamming_radius: int = 1
    """N_b: buckets within this Hamming distance of a query code are probed."""
    bucket_cap: int = 100
    """Buckets holding more than this many reference images are ignored."""
    per_query: int = 10
    """N_r: candidates (nearest by full-descriptor L2) kept per query image."""
    seeds: int = 10
    """K: initial hypotheses, the pairs of C with the smallest L2 distance."""
    keep: int = 10
    """K': hypotheses expanded per preemption iteration."""
    iterations: int = 10
    """M: preemption iterations."""
    inconsistency_m: float = 1.0
    """T_p: a new constraint's poses must be farther apart than this in the parent's merged map."""
    match_radius_m: float = 10.0
    """D: correspondence and consistency threshold."""
    odometry_translation_noise: float = 0.01
    """Standard deviation of the translation noise as a fraction of the distance travelled."""
    odometry_rotation_noise_per_m: float = 0.01
    """Standard deviation of the heading noise per metre travelled (rad/m)."""
    odometry_rotation_noise_fraction: float = 0.01
    """Standard deviation of the heading noise as a fraction of the angle turned."""
    pose_spacing_m: float = 1.0
    """Down-sampling: about one pose per this many metres travelled."""
    loop_travel_m: float = 100.0
    """Two poses this far apart in travel distance that see the same place make a large loop."""
    top_x: tuple[int, ...] = (1, 2, 5, 10)
    """Evaluation depths: means over the top-X ranked hypotheses."""
    loop_sigma_xy_m: float = 5.0
    """Standard deviation (metres) of a loop constraint's translation (relative pose = identity).
    5 m, chosen by the loop-model study on the seed-1 synthetic build (docs/baselines.md): two
    views of one place are metres apart, and a tighter loop bends both maps onto them."""
    loop_sigma_theta_rad: float = 0.5
    """Standard deviation (radians) of a loop constraint's rotation."""
    solver_max_iterations: int = 100
    """Iteration cap of the nonlinear least-squares solver."""
    # --- retrieval front-ends (docs/retrieval.md) ---
    retrieval: str = "paper"
    """Retrieval front-end: "paper" (the paper's 20-bit hash table, the default), "exact"
    (brute-force L2 k-NN over all reference images), "ann" (faiss nearest neighbours over the PCA
    features), "multihash" (several hash tables of independent bits) or "sequence" (pairs scored
    by their neighbours along both maps); docs/retrieval.md."""
    ann_index: str = "flat"
    """``ann``: the faiss index over the PCA features: "flat" (exhaustive), "hnsw" or "ivf"."""
    ann_candidates: int = 21
    """``ann``: nearest references per query image in PCA space, re-ranked by full-descriptor L2.
    Each one costs about 1.6 ms of search per 2,600 query images (re-rank and faiss top-k). 21 is
    the fewest that keep at least 0.96 of the exact top-10 on every one of the 12 ``--seed 1``
    whole-session pairs (20: 0.955 on the worst, 0.960 mean; 21: 0.961, 0.966; 25: 0.977, 0.981;
    docs/retrieval.md)."""
    pca_power_iterations: int = 2
    """``ann`` and ``multihash``: power iterations of their randomized PCA subspace (more: closer to
    the exact leading subspace, slower fit)."""
    ann_hnsw_m: int = 32
    """``ann`` with "hnsw": graph links per node."""
    ann_hnsw_ef_construction: int = 80
    """``ann`` with "hnsw": candidate list length while building the graph."""
    ann_hnsw_ef_search: int = 96
    """``ann`` with "hnsw": candidate list length while searching (at least ``ann_candidates``)."""
    ann_ivf_lists: int = 64
    """``ann`` with "ivf": k-means cells (capped at one per 39 reference images)."""
    ann_ivf_probe: int = 8
    """``ann`` with "ivf": cells visited per query image."""
    multihash_tables: int = 8
    """``multihash``: hash tables; table 0 holds the paper's codes, the others codes of random
    rotations of the PCA features (each ``code_bits`` bits)."""
    multihash_radius: int = 2
    """``multihash``: Hamming radius probed in every table."""
    multihash_seed: int = 0
    """``multihash``: seed of the random rotations (recorded, so the tables can be rebuilt)."""
    sequence_window: int = 20
    """``sequence``: neighbours on each side of a pair (poses along both maps) whose descriptor
    distances are averaged: a window of 2 * sequence_window + 1 poses (about that many metres at
    the default pose spacing; chosen on the ``--seed 1`` synthetic benchmark, docs/retrieval.md)."""
    sequence_normalise: bool = True
    """``sequence``: contrast-normalise the distance matrix before averaging, each query image's row
    and then each reference image's column (SeqSLAM's contrast enhancement), so that images that
    look like every place do not dominate."""
    solver_optimizer: str = "gauss-newton"
    """Optimizer of the merged pose graph: "gauss-newton" or "levenberg-marquardt" (docs/rerank.md
    gives the measurement behind the default)."""
    # --- solver ---
    solver: str = "chain"
    """Solver of the merged pose graph's Gauss-Newton: "chain" (our exact solver exploiting the two
    odometry chains, docs/rerank.md; it hands a solve it cannot finish over to gtsam) or "gtsam"
    (gtsam's own Gauss-Newton, the reference). Levenberg-Marquardt always runs in gtsam."""
    solver_handover: tuple[str, ...] = ()
    """Chain-solver outcomes, besides numerical failures (always handed over), that are solved
    again by gtsam from the same initial values: any of "diverged" and "max-iterations" (the
    iteration cap). None by default: the chain solver iterates as gtsam does, and on the
    benchmark every solve it failed gtsam failed too (docs/rerank.md)."""
    # --- PCM and GNC baselines (anchors): deformap.consistency, deformap.methods.pcm / gnc ---
    pcm_probability: float = 0.99
    """Probability (0 < p < 1) of the chi-square bound (3 dof) below which two correspondences'
    cycle error (squared Mahalanobis norm, dimensionless) counts as pairwise consistent; GNC's
    inlier bound on a loop's whitened residual is the same quantile."""
    pcm_cliques: int = 10
    """Hypotheses of pcm: the maximum clique, then the maximum clique of the pairs left, and so on."""
    pcm_clique_budget: int = 5_000
    """Work cap of pcm's exact maximum-clique searches on one task: maximal cliques they may
    enumerate together (a count, not seconds, so results do not depend on the machine's load);
    after that pcm takes greedy cliques and flags them."""
    gnc_max_candidates: int = 500
    """Loop candidates of one gnc run: all of C up to this many pairs, else this many pairs of C
    closest together in the seed's rigid alignment (keeps dense C tractable)."""
    gnc_inner_iterations: int = 1
    """Gauss-Newton iterations per graduated step of gnc (gtsam's base optimizer's
    ``maxIterations``): 1 makes each step one Gauss-Newton update warm-started from the last step
    (docs/baselines.md measures it against solving every step to convergence)."""
    gnc_skip_covered_seeds: bool = True
    """gnc runs once per basin: a seed whose own pair and every candidate it starts with weight 1
    an earlier seed's run accepted as inliers takes that run's answer instead of a run of its own
    (never when C exceeds gnc_max_candidates; docs/baselines.md measures it against one run per
    seed); False runs every seed."""
    # --- robust method (deformap.methods.robust; docs/robust.md gives the measurement behind each default) ---
    robust_consistency: bool = True
    """Loops of a robust hypothesis: a pairwise-consistent subset of C holding its seed (the PCM
    cycle test of deformap.consistency); false: every pair of C within D in the seed's rigid
    alignment (the paper's notion of consistency)."""
    robust_neighbourhood_cap: int = 300
    """Most pairs of C (chosen by robust_neighbourhood_order among those consistent with the
    seed) whose mutual consistency is tested per seed: bounds the cost on a dense C to this many
    squared tests."""
    robust_neighbourhood_order: str = "score"
    """Which consistent pairs fill a capped neighbourhood: "score" (the best by retrieval
    distance, lowest first) or "cycle" (the smallest cycle error with the seed). Far from the seed
    noisy odometry passes many aliased pairs, and the smallest cycle errors are those whose offset
    happens to cancel the drift: on the seed-1 Nordland build "cycle" kept a third of the true
    pairs (docs/robust.md, "Neighbourhood order and capped solves")."""
    robust_residual_gate: bool = True
    """After each solve drop the loops whose whitened residual exceeds the chi-square bound
    (3 dof, pcm_probability) and solve again; the seed's loop is always kept."""
    robust_augment_rounds: int = 1
    """Rounds of guided augmentation (0: off): loops beyond C between poses that the aligned
    hypothesis puts within robust_augment_radius_m of each other and whose descriptors are close."""
    robust_augment_radius_m: float = 10.0
    """Search radius (metres, in the merged map) of guided augmentation."""
    robust_augment_quantile: float = 1.0
    """A guided pair's descriptor L2 distance must be at most this quantile (0 < q <= 1) of C's
    distances (1: the largest distance retrieval accepted)."""
    robust_augment_rank: int = 0
    """A guided pair (q, r) needs r among q's this many nearest reference images by descriptor L2
    over the whole reference map (0: no such test)."""
    robust_loop_sigma_xy_m: float | None = 1.0
    """Loop position sigma (metres) of the robust method's test and solves; None: loop_sigma_xy_m.
    1 m: the value the robust method was tuned with on the seed-1 builds (docs/robust.md)."""
    robust_loop_sigma_theta_rad: float | None = None
    """Loop heading sigma (radians) of the robust method; None: loop_sigma_theta_rad."""
    robust_retrieval: str | None = "sequence"
    """Retrieval front-end of the robust method (one of RETRIEVAL_FRONT_ENDS; None: the configured
    ``retrieval``, as the paper's methods). "sequence": the best by F@1 for robust on the seed-1
    synthetic and Nordland builds (docs/robust.md); ``robust-configured`` runs it on ``retrieval``."""
    robust_solver: str = "chain"
    """Solver of the robust method's graphs ("gtsam" or "chain", as ``solver``). The chain solver
    (sparse since this round) gave the same F as gtsam on the seed-1 synthetic and Nordland
    builds in about 0.6 of the time (docs/robust.md)."""
    robust_max_iterations: int | None = 15
    """Gauss-Newton iterations of one robust solve before it stops (then judged by
    robust_accept_capped); None: solver_max_iterations. A solve that needs more fights
    false loops: on the seed-1 Nordland build 15 gave F@1 .915 / .888 at half the time of 100
    (.846 / .888); docs/robust.md."""
    robust_accept_capped: bool = True
    """A robust solve stopped by robust_max_iterations keeps its last iterate when that lowered
    the graph error (the residual gate then judges its loops, the next solve starts from it);
    false: it counts as failed and the hypothesis keeps its previous solution. Gauss-Newton from
    a seed's rigid alignment under drifting odometry can need more than the cap, or settle without
    meeting the relative tolerance on a stiff (precise) map: failing there left true hypotheses
    rigid (docs/robust.md, "Neighbourhood order and capped solves")."""
    robust_score: str = "loops"
    """Ranking of robust hypotheses: "loops" (loops held after the gate), "support" (pairs of C
    among them) or "paper" (pairs of C within D in the merged map)."""
    robust_distinct: bool = True
    """Rank each constraint set once (a second seed that reaches the same set adds nothing)."""
    robust_min_score_ratio: float = 0.5
    """Drop hypotheses scoring below this fraction (0 <= f <= 1) of the best one's score."""
    robust_evidence_alpha: float = 0.05
    """Drop a hypothesis that a better-ranked kept one outweighs on the loops where the two
    disagree (one-sided sign test at this level, 0 <= alpha < 1; 0: off;
    deformap.methods.robust_rank)."""
    whole_session: WholeSessionParams = field(default_factory=WholeSessionParams)
    """Whole-session matching (issue 23, docs/verdict.md): seeds along the whole query, the loop
    gate's heading check and the verdict (:class:`deformap.whole_params.WholeSessionParams`)."""
    # --- multi-session merge (deformap merge, docs/merge.md) ---
    merge_min_loops: int = 30
    """A pair of sessions is accepted only with at least this many loops that pass the chi-square
    test after a robust solve of the pair's merged graph (consistent under both odometries)."""
    merge_min_overlap_m: float = 100.0
    """... and only if those loops cover a stretch of at least this many metres of travel in each
    session (bins of ``match_radius_m`` holding at least ``merge_bin_loops`` loops each, gaps of at
    most ``merge_max_gap_m``): a look-alike place matches over a few tens of metres at most."""
    merge_bin_loops: int = 3
    """Consistent loops a travel bin of ``match_radius_m`` needs to count towards the stretch."""
    merge_max_gap_m: float = 20.0
    """Longest run of travel (m) without supported bins that a stretch may bridge."""
    merge_probability: float = 0.99
    """Chi-square probability (3 dof) of a loop's residual test, in the pair and the joint graph."""
    merge_max_heading_rad: float = 0.15
    """A loop counts as consistent only if its two poses face the same way within this (radians)
    in the solved map, in the pair's test and in the joint gathering. A correspondence is a view
    of the same scene, and the loop says "same pose"; two poses within D at a corner or a crossing
    face different ways, pass the chi-square test under the loose loop heading sigma, and as an
    identity loop turn the soft odometry heading (docs/merge.md, "The loops")."""
    merge_joint_rounds: int = 0
    """Rounds of joint-level loop gathering after the first joint solve (0: none). Each round reads
    every pair's dense C again in the joint map and solves again (docs/merge.md, "Joint-level
    gathering"); measured on the seed-1 world it made the map worse, so it is off by default."""
    merge_hypotheses: int = 10
    """The pair's best hypothesis is, among the method's top this many, the one whose merged map
    has the most pairs of the dense (exact) C within D: the paper's score on all of C."""
    merge_max_loops: int = 500
    """At most this many loops per accepted pair go into the joint graph (evenly spread over the
    query's travel), so the joint solve stays small."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form parameters of optional components, recorded with the rest."""

    def __post_init__(self) -> None:
        # Types first (integers that are not booleans, finite numbers, lists where lists are
        # meant), so the range checks below never see a value of the wrong kind.
        check_field_types(self)
        try:  # a config read from JSON holds the nested parameters as an object
            object.__setattr__(self, "whole_session", WholeSessionParams.from_dict(self.whole_session))
        except (WholeSessionParamsError, TypeError) as exc:
            raise ConfigError(f"config field {exc}") from None
        positive_ints = ("pca_dim", "code_bits", "per_query", "seeds", "solver_max_iterations", "merge_min_loops",
                         "merge_bin_loops", "merge_max_loops", "merge_hypotheses")
        for name in positive_ints:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"config field '{name}': must be a positive integer, got {value!r}")
        for name in ("hamming_radius", "bucket_cap", "keep", "iterations", "merge_joint_rounds"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 0:
                raise ConfigError(f"config field '{name}': must be a non-negative integer, got {value!r}")
        if self.code_bits > 62:
            raise ConfigError(f"config field 'code_bits': at most 62 bits are supported, got {self.code_bits}")
        if self.hamming_radius > self.code_bits:
            raise ConfigError(
                f"config field 'hamming_radius': must not exceed code_bits={self.code_bits}, got {self.hamming_radius}"
            )
        for name in (
            "inconsistency_m",
            "match_radius_m",
            "pose_spacing_m",
            "loop_travel_m",
            "loop_sigma_xy_m",
            "loop_sigma_theta_rad",
            "merge_min_overlap_m",
            "merge_max_heading_rad",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"config field '{name}': must be a positive number, got {value!r}")
        for name in (
            "odometry_translation_noise",
            "odometry_rotation_noise_per_m",
            "odometry_rotation_noise_fraction",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0):
                raise ConfigError(f"config field '{name}': must be a non-negative number, got {value!r}")
        for name in ("ann_candidates", "ann_hnsw_m", "ann_hnsw_ef_construction", "ann_hnsw_ef_search",
                     "ann_ivf_lists", "ann_ivf_probe", "multihash_tables"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"config field '{name}': must be a positive integer, got {value!r}")
        for name in ("pca_power_iterations", "multihash_radius", "multihash_seed", "sequence_window"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ConfigError(f"config field '{name}': must be a non-negative integer, got {value!r}")
        if self.ann_index not in ("flat", "hnsw", "ivf"):
            raise ConfigError(f"config field 'ann_index': must be 'flat', 'hnsw' or 'ivf', got {self.ann_index!r}")
        if self.multihash_radius > self.code_bits:
            raise ConfigError(f"config field 'multihash_radius': must not exceed code_bits={self.code_bits}, "
                              f"got {self.multihash_radius}")
        if not isinstance(self.sequence_normalise, bool):
            raise ConfigError(f"config field 'sequence_normalise': must be true or false, got {self.sequence_normalise!r}")
        if self.retrieval not in RETRIEVAL_FRONT_ENDS:
            raise ConfigError(
                f"config field 'retrieval': must be one of {', '.join(RETRIEVAL_FRONT_ENDS)}, got {self.retrieval!r}"
            )
        if self.solver_optimizer not in names(Optimizer):
            raise ConfigError(
                "config field 'solver_optimizer': must be 'gauss-newton' or 'levenberg-marquardt', "
                f"got {self.solver_optimizer!r}"
            )
        if self.solver not in names(Solver):
            raise ConfigError(f"config field 'solver': must be 'chain' or 'gtsam', got {self.solver!r}")
        if not isinstance(self.solver_handover, tuple) or any(
            h not in names(Handover) for h in self.solver_handover
        ):
            raise ConfigError(
                "config field 'solver_handover': must be a list of 'diverged' and 'max-iterations', "
                f"got {self.solver_handover!r}"
            )
        if not (isinstance(self.pcm_probability, (int, float)) and 0.0 < self.pcm_probability < 1.0):
            raise ConfigError(f"config field 'pcm_probability': must be a number in (0, 1), got {self.pcm_probability!r}")
        if not isinstance(self.pcm_cliques, int) or isinstance(self.pcm_cliques, bool) or self.pcm_cliques < 1:
            raise ConfigError(f"config field 'pcm_cliques': must be a positive integer, got {self.pcm_cliques!r}")
        if not isinstance(self.pcm_clique_budget, int) or isinstance(self.pcm_clique_budget, bool) \
                or self.pcm_clique_budget < 0:
            raise ConfigError(
                f"config field 'pcm_clique_budget': must be a non-negative integer, got {self.pcm_clique_budget!r}")
        for name in ("gnc_max_candidates", "gnc_inner_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"config field '{name}': must be a positive integer, got {value!r}")
        if not isinstance(self.gnc_skip_covered_seeds, bool):
            raise ConfigError(
                f"config field 'gnc_skip_covered_seeds': must be true or false, got {self.gnc_skip_covered_seeds!r}")
        self._validate_robust()
        if not (isinstance(self.merge_max_gap_m, (int, float)) and self.merge_max_gap_m >= 0):
            raise ConfigError(f"config field 'merge_max_gap_m': must be a non-negative number, got {self.merge_max_gap_m!r}")
        if not (isinstance(self.merge_probability, float) and 0.0 < self.merge_probability < 1.0):
            raise ConfigError(f"config field 'merge_probability': must be a number in (0, 1), got {self.merge_probability!r}")
        if not self.top_x or any((not isinstance(x, int)) or x < 1 for x in self.top_x):
            raise ConfigError(f"config field 'top_x': must be positive integers, got {self.top_x!r}")

    def _validate_robust(self) -> None:
        for name in ("robust_consistency", "robust_residual_gate", "robust_distinct", "robust_accept_capped"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"config field '{name}': must be true or false, got {getattr(self, name)!r}")
        for name, low in (("robust_neighbourhood_cap", 1), ("robust_augment_rounds", 0), ("robust_augment_rank", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"config field '{name}': must be an integer >= {low}, got {value!r}")
        if not (isinstance(self.robust_augment_radius_m, (int, float)) and self.robust_augment_radius_m > 0):
            raise ConfigError(f"config field 'robust_augment_radius_m': must be a positive number, "
                              f"got {self.robust_augment_radius_m!r}")
        if not (isinstance(self.robust_augment_quantile, (int, float)) and 0 < self.robust_augment_quantile <= 1):
            raise ConfigError(f"config field 'robust_augment_quantile': must be a number in (0, 1], "
                              f"got {self.robust_augment_quantile!r}")
        for name in ("robust_loop_sigma_xy_m", "robust_loop_sigma_theta_rad"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"config field '{name}': must be a positive number or null, got {value!r}")
        it = self.robust_max_iterations
        if it is not None and (not isinstance(it, int) or isinstance(it, bool) or it < 1):
            raise ConfigError(f"config field 'robust_max_iterations': must be an integer >= 1 or null, got {it!r}")
        if self.robust_retrieval is not None and self.robust_retrieval not in RETRIEVAL_FRONT_ENDS:
            raise ConfigError(f"config field 'robust_retrieval': must be null or one of "
                              f"{', '.join(RETRIEVAL_FRONT_ENDS)}, got {self.robust_retrieval!r}")
        if self.robust_solver not in ("gtsam", "chain"):
            raise ConfigError(f"config field 'robust_solver': must be 'gtsam' or 'chain', got {self.robust_solver!r}")
        if self.robust_neighbourhood_order not in ("score", "cycle"):
            raise ConfigError(f"config field 'robust_neighbourhood_order': must be 'score' or 'cycle', "
                              f"got {self.robust_neighbourhood_order!r}")
        if self.robust_score not in ("loops", "support", "paper"):
            raise ConfigError(f"config field 'robust_score': must be 'loops', 'support' or 'paper', "
                              f"got {self.robust_score!r}")
        if not (isinstance(self.robust_min_score_ratio, (int, float)) and 0 <= self.robust_min_score_ratio <= 1):
            raise ConfigError(f"config field 'robust_min_score_ratio': must be a number in [0, 1], "
                              f"got {self.robust_min_score_ratio!r}")
        alpha = self.robust_evidence_alpha
        if not (isinstance(alpha, (int, float)) and not isinstance(alpha, bool) and 0 <= alpha < 1):
            raise ConfigError(f"config field 'robust_evidence_alpha': must be a number in [0, 1), got {alpha!r}")

    def odometry_noise(self) -> OdometryNoise:
        """The odometry noise model (docs/design.md, "Benchmark") these parameters describe."""
        return OdometryNoise(
            translation_noise=self.odometry_translation_noise,
            rotation_noise_per_m=self.odometry_rotation_noise_per_m,
            rotation_noise_fraction=self.odometry_rotation_noise_fraction,
        )

    def to_dict(self) -> dict[str, Any]:
        """All parameters as a JSON-ready dict."""
        out = dataclasses.asdict(self)
        out["top_x"] = list(self.top_x)
        out["solver_handover"] = list(self.solver_handover)
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Config:
        """Build a config from :meth:`to_dict` output; unknown keys raise :class:`ConfigError`."""
        if not isinstance(values, dict):  # a result file's 'config' may hold anything
            raise ConfigError(f"config: expected an object of parameters, got {type(values).__name__}")
        values = _legacy_retrieval(dict(values))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"config: unknown field(s) {', '.join(unknown)}")
        values = dict(values)
        for name in tuple_fields(cls):  # JSON lists -> tuples; anything else is left to the type check
            if isinstance(values.get(name), list):
                values[name] = tuple(values[name])
        return cls(**values)

    def replace(self, **changes: Any) -> Config:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _legacy_retrieval(values: dict[str, Any]) -> dict[str, Any]:
    """Read the boolean ``brute_force_retrieval`` of older config files and benchmark manifests as
    ``retrieval``: true -> "exact", false -> the default (it was replaced by ``retrieval``)."""
    if "brute_force_retrieval" not in values:
        return values
    legacy = values.pop("brute_force_retrieval")
    if not isinstance(legacy, bool):
        raise ConfigError(f"config field 'brute_force_retrieval': must be true or false, got {legacy!r} "
                          "(it was replaced by 'retrieval': write {\"retrieval\": \"exact\"})")
    if legacy:
        if values.get("retrieval", "exact") != "exact":
            raise ConfigError(f"config: 'brute_force_retrieval': true contradicts 'retrieval': "
                              f"{values['retrieval']!r} (drop the old field)")
        values["retrieval"] = "exact"
    return values
