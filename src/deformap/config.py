"""The parameters of the matching pipeline, with the paper's defaults (docs/design.md, "Parameters").

:class:`Config` is composed of small frozen sections, one per part that reads them: retrieval and
its front-ends (:class:`RetrievalConfig`), the paper's methods (:class:`PaperConfig`), the loop
model (:class:`deformap.loopmodel.LoopModel`), the solver (:class:`SolverConfig`), each further
method (:class:`PcmConfig`, :class:`GncConfig`, :class:`RobustConfig`) and the merge
(:class:`MergeConfig`); the odometry noise model is :class:`deformap.odometry.OdometryNoise`.
Every JSON output records ``Config.to_dict()`` (sections as nested objects) so a result can be
reproduced exactly.

Config files written by earlier versions hold flat keys (``"robust_solver": "gtsam"``,
``"loop_sigma_xy_m": 5.0``); :data:`FLAT_KEYS` is the one table that says where each of them
lives now, and :meth:`Config.from_dict` and :meth:`Config.replace` read them through it. A key
whose knob was removed fails with one line saying so (:data:`REMOVED_KEYS`), unless it holds the
value the knob had by default (then it changed nothing and is dropped).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from deformap.config_checks import check_field_types, check_range, tuple_fields
from deformap.errors import ConfigError
from deformap.kinds import Handover, Optimizer, Solver, names
from deformap.loopmodel import LoopModel
from deformap.odometry import OdometryNoise
from deformap.whole_params import WholeSessionParams

RETRIEVAL_FRONT_ENDS: tuple[str, ...] = ("paper", "exact", "ann", "multihash", "sequence")
"""Names of the built-in retrieval front-ends. The registry (:mod:`deformap.retrieval.registry`)
is the list that counts: a front-end registered later is valid too (the config layer cannot
import retrieval, so :class:`RetrievalConfig` checks names when retrieval runs, and a test checks
that the registry holds these)."""


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def _non_negative_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _positive(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0


def _non_negative(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value >= 0


def _probability(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 < value < 1.0


class _Section:
    """What every section shares: ``replace`` (validated again) and its key prefix in messages."""

    PREFIX = ""

    def replace(self, **changes: Any) -> Any:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]

    def _check(self) -> None:
        check_field_types(self, self.PREFIX)


# --- retrieval and its front-ends (deformap.retrieval; docs/retrieval.md) -------------------------


@dataclass(frozen=True)
class AnnConfig(_Section):
    """The ``ann`` front-end (faiss nearest neighbours over the PCA features)."""

    PREFIX = "retrieval.ann."
    index: str = "flat"
    """The faiss index over the PCA features: "flat" (exhaustive), "hnsw" or "ivf"."""
    candidates: int = 21
    """Nearest references per query image in PCA space, re-ranked by full-descriptor L2: the
    fewest that keep at least 0.96 of the exact top-10 on every ``--seed 1`` whole-session pair
    (docs/retrieval.md has the measurement)."""
    hnsw_m: int = 32
    """With "hnsw": graph links per node."""
    hnsw_ef_construction: int = 80
    """With "hnsw": candidate list length while building the graph."""
    hnsw_ef_search: int = 96
    """With "hnsw": candidate list length while searching (at least ``candidates``)."""
    ivf_lists: int = 64
    """With "ivf": k-means cells (capped at one per 39 reference images)."""
    ivf_probe: int = 8
    """With "ivf": cells visited per query image."""

    def __post_init__(self) -> None:
        self._check()
        check_range(self.index in ("flat", "hnsw", "ivf"), self.PREFIX + "index", "'flat', 'hnsw' or 'ivf'", self.index)
        for name in ("candidates", "hnsw_m", "hnsw_ef_construction", "hnsw_ef_search", "ivf_lists", "ivf_probe"):
            check_range(_positive_int(getattr(self, name)), self.PREFIX + name, "a positive integer", getattr(self, name))


@dataclass(frozen=True)
class MultihashConfig(_Section):
    """The ``multihash`` front-end (several hash tables of independent bits)."""

    PREFIX = "retrieval.multihash."
    tables: int = 8
    """Hash tables; table 0 holds the paper's codes, the others codes of random rotations of the
    PCA features (each ``code_bits`` bits)."""
    radius: int = 2
    """Hamming radius probed in every table."""
    seed: int = 0
    """Seed of the random rotations (recorded, so the tables can be rebuilt)."""

    def __post_init__(self) -> None:
        self._check()
        check_range(_positive_int(self.tables), self.PREFIX + "tables", "a positive integer", self.tables)
        for name in ("radius", "seed"):
            check_range(_non_negative_int(getattr(self, name)), self.PREFIX + name, "a non-negative integer",
                        getattr(self, name))


@dataclass(frozen=True)
class SequenceConfig(_Section):
    """The ``sequence`` front-end (pairs scored by their neighbours along both maps)."""

    PREFIX = "retrieval.sequence."
    window: int = 20
    """Neighbours on each side of a pair (poses along both maps) whose descriptor distances are
    averaged: a window of 2 * window + 1 poses (about that many metres at the default pose
    spacing; chosen on the ``--seed 1`` synthetic benchmark, docs/retrieval.md)."""
    normalise: bool = True
    """Contrast-normalise the distance matrix before averaging, each query image's row and then
    each reference image's column (SeqSLAM's contrast enhancement), so that images that look like
    every place do not dominate."""

    def __post_init__(self) -> None:
        self._check()
        check_range(_non_negative_int(self.window), self.PREFIX + "window", "a non-negative integer", self.window)


@dataclass(frozen=True)
class RetrievalConfig(_Section):
    """Retrieval (docs/design.md, "Retrieval"): the front-end, the paper's hash-table parameters
    and each further front-end's own section."""

    PREFIX = "retrieval."
    front_end: str = "paper"
    """Retrieval front-end: "paper" (the paper's 20-bit hash table, the default), "exact"
    (brute-force L2 k-NN), "ann", "multihash" or "sequence" (docs/retrieval.md), or any
    front-end registered later."""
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
    pca_power_iterations: int = 2
    """``ann`` and ``multihash``: power iterations of their randomized PCA subspace (more: closer
    to the exact leading subspace, slower fit)."""
    ann: AnnConfig = field(default_factory=AnnConfig)
    multihash: MultihashConfig = field(default_factory=MultihashConfig)
    sequence: SequenceConfig = field(default_factory=SequenceConfig)

    def __post_init__(self) -> None:
        self._check()
        check_range(isinstance(self.front_end, str) and bool(self.front_end), "retrieval.front_end",
                    "the name of a retrieval front-end", self.front_end)
        for name in ("pca_dim", "code_bits", "per_query", "seeds"):
            check_range(_positive_int(getattr(self, name)), self.PREFIX + name, "a positive integer", getattr(self, name))
        for name in ("hamming_radius", "bucket_cap", "pca_power_iterations"):
            check_range(_non_negative_int(getattr(self, name)), self.PREFIX + name, "a non-negative integer",
                        getattr(self, name))
        check_range(self.code_bits <= 62, "retrieval.code_bits", "at most 62 (bits supported)", self.code_bits)
        check_range(self.hamming_radius <= self.code_bits, "retrieval.hamming_radius",
                    f"at most code_bits={self.code_bits}", self.hamming_radius)
        check_range(self.multihash.radius <= self.code_bits, "retrieval.multihash.radius",
                    f"at most code_bits={self.code_bits}", self.multihash.radius)


# --- the paper's methods, the solver, the loop model ---------------------------------------------


@dataclass(frozen=True)
class PaperConfig(_Section):
    """The paper's preemptive re-ranking (``single`` and ``multiple``; docs/design.md, "Re-ranking")."""

    PREFIX = "paper."
    keep: int = 10
    """K': hypotheses expanded per preemption iteration."""
    iterations: int = 10
    """M: preemption iterations."""
    inconsistency_m: float = 1.0
    """T_p (metres): a new constraint's poses must be farther apart than this in the parent's merged map."""

    def __post_init__(self) -> None:
        self._check()
        for name in ("keep", "iterations"):
            check_range(_non_negative_int(getattr(self, name)), self.PREFIX + name, "a non-negative integer",
                        getattr(self, name))
        check_range(_positive(self.inconsistency_m), "paper.inconsistency_m", "a positive number", self.inconsistency_m)


@dataclass(frozen=True)
class SolverConfig(_Section):
    """The merged pose graph's nonlinear least-squares solver (deformap.posegraph; docs/rerank.md)."""

    PREFIX = "solver."
    kind: str = "chain"
    """"chain" (our exact Gauss-Newton exploiting the two odometry chains; it hands a solve it
    cannot finish over to gtsam) or "gtsam" (gtsam's own Gauss-Newton, the reference).
    Levenberg-Marquardt always runs in gtsam."""
    optimizer: str = "gauss-newton"
    """"gauss-newton" or "levenberg-marquardt" (docs/rerank.md gives the measurement behind the default)."""
    max_iterations: int = 100
    """Iteration cap of one solve."""
    line_search: bool = False
    """Chain solver: halve a Gauss-Newton step that raises the error until it lowers it (at most 10
    times; a backtracking line search along the Gauss-Newton direction, each step's first trial
    twice the length the last one took, at most whole), so the error never rises from one
    iteration to the next. Off by default here, so the paper's methods and the evaluation's
    ceilings iterate exactly as gtsam's Gauss-Newton does; robust turns it on for its own solves
    (``robust.line_search``)."""
    handover: tuple[str, ...] = ()
    """Chain-solver outcomes, besides numerical failures (always handed over), solved again by
    gtsam from the same initial values: any of "diverged" and "max-iterations". None by default:
    on the benchmark every solve the chain solver failed gtsam failed too (docs/rerank.md)."""

    def __post_init__(self) -> None:
        self._check()
        check_range(self.kind in names(Solver), "solver.kind", "'chain' or 'gtsam'", self.kind)
        check_range(self.optimizer in names(Optimizer), "solver.optimizer", "'gauss-newton' or 'levenberg-marquardt'",
                    self.optimizer)
        check_range(_positive_int(self.max_iterations), "solver.max_iterations", "a positive integer", self.max_iterations)
        check_range(isinstance(self.line_search, bool), "solver.line_search", "true or false", self.line_search)
        check_range(isinstance(self.handover, tuple) and all(h in names(Handover) for h in self.handover),
                    "solver.handover", "a list of 'diverged' and 'max-iterations'", self.handover)


# --- further methods (deformap.methods) ------------------------------------------------------------


@dataclass(frozen=True)
class PcmConfig(_Section):
    """The ``pcm`` baseline (deformap.consistency, deformap.methods.pcm) and the chi-square
    probability of the pairwise-consistency test that ``gnc`` and ``robust`` share."""

    PREFIX = "pcm."
    probability: float = 0.99
    """Probability (0 < p < 1) of the chi-square bound (3 dof) below which two correspondences'
    cycle error (squared Mahalanobis norm, dimensionless) counts as pairwise consistent; GNC's
    inlier bound on a loop's whitened residual and robust's residual gate use the same quantile."""
    cliques: int = 10
    """Hypotheses of pcm: the maximum clique, then the maximum clique of the pairs left, and so on."""
    clique_budget: int = 5_000
    """Work cap of pcm's exact maximum-clique searches on one task: maximal cliques they may
    enumerate together (a count, not seconds, so results do not depend on the machine's load);
    after that pcm takes greedy cliques and flags them."""

    def __post_init__(self) -> None:
        self._check()
        check_range(_probability(self.probability), "pcm.probability", "a number in (0, 1)", self.probability)
        check_range(_positive_int(self.cliques), "pcm.cliques", "a positive integer", self.cliques)
        check_range(_non_negative_int(self.clique_budget), "pcm.clique_budget", "a non-negative integer",
                    self.clique_budget)


@dataclass(frozen=True)
class GncConfig(_Section):
    """The ``gnc`` baseline (deformap.methods.gnc; docs/baselines.md)."""

    PREFIX = "gnc."
    max_candidates: int = 500
    """Loop candidates of one gnc run: all of C up to this many pairs, else this many pairs of C
    closest together in the seed's rigid alignment (keeps dense C tractable)."""
    inner_iterations: int = 1
    """Gauss-Newton iterations per graduated step (gtsam's base optimizer's ``maxIterations``):
    1 makes each step one update warm-started from the last (docs/baselines.md measures it)."""
    skip_covered_seeds: bool = True
    """Run once per basin: a seed whose own pair and every candidate it starts with weight 1 an
    earlier seed's run accepted takes that run's answer (never when C exceeds max_candidates;
    docs/baselines.md measures it against one run per seed); False runs every seed."""

    def __post_init__(self) -> None:
        self._check()
        for name in ("max_candidates", "inner_iterations"):
            check_range(_positive_int(getattr(self, name)), self.PREFIX + name, "a positive integer", getattr(self, name))


@dataclass(frozen=True)
class RobustConfig(_Section):
    """The ``robust`` method (deformap.methods.robust; docs/robust.md gives the measurement behind
    each default, all chosen on the seed-1 builds)."""

    PREFIX = "robust."
    consistency: bool = True
    """Loops of a hypothesis: a pairwise-consistent subset of C holding its seed (the PCM cycle
    test); false: every pair of C within D in the seed's rigid alignment (the paper's notion)."""
    neighbourhood_cap: int = 300
    """Most pairs of C consistent with the seed whose mutual consistency is tested per seed:
    bounds the cost on a dense C to this many squared tests."""
    neighbourhood_order: str = "score"
    """Which consistent pairs fill a capped neighbourhood: "score" (the best by retrieval
    distance) or "cycle" (the smallest cycle error with the seed; kept for
    ``benchmarks/robust_ablation.py``: on the seed-1 Nordland build it kept a third of the true
    pairs, docs/robust.md)."""
    spread_neighbourhood: bool = False
    """On whole sessions (seeds from along the query), a capped neighbourhood takes each query
    pose's best-ranked consistent pair first and fills the rest of the cap by rank: C holds
    several reference poses per query pose, and taken by rank alone the cap can cover a few tens
    of metres of the query. Off: on the seed-1 16-session world look-alike stretches spread past
    the verdict's 100 m as well (docs/robust.md, "A neighbourhood spread along the query")."""
    residual_gate: bool = True
    """After each solve drop the loops whose whitened residual exceeds the chi-square bound
    (3 dof, ``pcm.probability``) and solve again; the seed's loop is always kept."""
    augment_rounds: int = 1
    """Rounds of guided augmentation (0: off): loops beyond C between poses the aligned hypothesis
    puts within ``augment_radius_m`` of each other and whose descriptors are close."""
    augment_radius_m: float = 10.0
    """Search radius (metres, in the merged map) of guided augmentation."""
    grow_rounds: int = 20
    """Most rounds of growth along the aligned streets (0: off): per query pose its best-scored pair
    of C that the solved map puts within D facing the same way joins as a loop, solved and gated,
    until a round adds none (the rule); the cap bounds the cost only. Measured on the seed 1-3
    whole-session worlds (docs/robust.md, "Growth")."""
    fill_rounds: int = 0
    """Rounds of growth of the rank-1 hypothesis beyond C (0: off, the default), on whole
    sessions whose verdict is "match" only: per query pose holding no loop, the reference pose its
    solved map puts within D facing the same way whose descriptor is nearest, if that L2 distance
    is at most C's largest, joins as a loop; solved and gated, until a round adds none or only
    fills in stretches of travel it held. Off: on the seed-1 16-session world it follows a map
    off the shared street onto look-alike streets (docs/robust.md, "Growth beyond C")."""
    standing_stretches: bool = True
    """Before growth, keep of a hypothesis's loops the main stretch and the other stretches that the
    main stretch's solved map does not refute (each tested as one measurement against its
    covariance there under the matching's loop model ``loops``: the merge's test,
    :mod:`deformap.methods.robust.stretches`); the others are dropped and the graph solved again
    (measured on the seed 1-3 whole-session worlds, docs/robust.md, "Standing stretches")."""
    far_stretches_stand_alone: bool = False
    """With ``standing_stretches``, on whole sessions (seeds from along the query): a stretch whose
    middle loop the main stretch's map places no better than D (the position sigma of the test's
    relative pose, the loop noise left out, above ``match_radius_m``) is a separate claim the main
    one cannot check, and is kept only when it
    covers ``whole_session.min_overlap_m`` of the query's travel on its own, the verdict's rule
    for a match. Off: on the seeds 1-3 16-session worlds 12 fewer maps worse than dead reckoning
    and 2 fewer wrong matches, but mean F@1 .854 -> .848 and 2 more missed matches, true far
    stretches shorter than 100 m going too (docs/robust.md, "Far stretches stand alone")."""
    loop_sigma_xy_m: float = 1.0
    """Loop position sigma (metres) of the robust method's test and solves, where the matching's
    loop model has 5 m: 1 m is the value the method was tuned with on the seed-1 builds
    (docs/robust.md); its heading sigma is the loop model's."""
    front_end: str | None = "sequence"
    """Retrieval front-end of the method (None: the configured ``retrieval.front_end``, as the
    paper's methods). "sequence": the best by F@1 on the seed-1 synthetic and Nordland builds
    (docs/robust.md); ``robust-configured`` runs the method on ``retrieval.front_end``."""
    solver: str = "chain"
    """Solver of the method's graphs ("gtsam" or "chain", as ``solver.kind``): the chain solver gave
    the same F as gtsam on the seed-1 synthetic and Nordland builds in about 0.6 of the time."""
    max_iterations: int = 15
    """Gauss-Newton iterations of one solve before it stops (then judged by ``accept_capped``):
    on the seed-1 Nordland build 15 gave F@1 .915 / .888 at half the time of 100 (.846 / .888)."""
    line_search: bool = True
    """The method's solves halve a Gauss-Newton step that raises the error (``solver.line_search``;
    each step starts at twice the last one's length): two whole sessions' maps start hundreds of
    metres to kilometres apart, where a whole step overshoots; on the seed-0 Nordland traverses
    every growth round's solve diverged, which stopped growth a quarter of the way along
    (docs/robust.md, "Growth on noisy odometry")."""
    accept_capped: bool = True
    """A solve stopped by ``max_iterations`` keeps its last iterate when that lowered the graph
    error (the residual gate then judges its loops); false: it counts as failed and the
    hypothesis keeps its previous solution (docs/robust.md, "Neighbourhood order and capped solves")."""
    score: str = "loops"
    """Ranking: "loops" (loops held after the gate), "support" (pairs of C among them) or "paper"
    (pairs of C within D in the merged map); the last two for ``benchmarks/robust_ablation.py``."""
    distinct: bool = True
    """Rank each constraint set once (a second seed that reaches the same set adds nothing)."""
    min_score_ratio: float = 0.5
    """Drop hypotheses scoring below this fraction (0 <= f <= 1) of the best one's score."""
    evidence_alpha: float = 0.05
    """Drop a hypothesis that a better-ranked kept one outweighs on the loops where the two
    disagree (one-sided sign test at this level, 0 <= alpha < 1; 0: off)."""

    def __post_init__(self) -> None:
        self._check()
        check_range(_positive_int(self.neighbourhood_cap), "robust.neighbourhood_cap", "an integer >= 1",
                    self.neighbourhood_cap)
        check_range(_non_negative_int(self.augment_rounds), "robust.augment_rounds", "an integer >= 0",
                    self.augment_rounds)
        check_range(_non_negative_int(self.grow_rounds), "robust.grow_rounds", "an integer >= 0", self.grow_rounds)
        check_range(_non_negative_int(self.fill_rounds), "robust.fill_rounds", "an integer >= 0", self.fill_rounds)
        check_range(_positive(self.augment_radius_m), "robust.augment_radius_m", "a positive number",
                    self.augment_radius_m)
        check_range(_positive(self.loop_sigma_xy_m), "robust.loop_sigma_xy_m", "a positive number", self.loop_sigma_xy_m)
        check_range(_positive_int(self.max_iterations), "robust.max_iterations", "an integer >= 1", self.max_iterations)
        check_range(self.front_end is None or bool(self.front_end), "robust.front_end",
                    "null or the name of a retrieval front-end", self.front_end)
        check_range(self.solver in ("gtsam", "chain"), "robust.solver", "'gtsam' or 'chain'", self.solver)
        check_range(isinstance(self.line_search, bool), "robust.line_search", "true or false", self.line_search)
        check_range(isinstance(self.spread_neighbourhood, bool), "robust.spread_neighbourhood", "true or false",
                    self.spread_neighbourhood)
        check_range(isinstance(self.far_stretches_stand_alone, bool), "robust.far_stretches_stand_alone",
                    "true or false", self.far_stretches_stand_alone)
        check_range(self.neighbourhood_order in ("score", "cycle"), "robust.neighbourhood_order", "'score' or 'cycle'",
                    self.neighbourhood_order)
        check_range(self.score in ("loops", "support", "paper"), "robust.score", "'loops', 'support' or 'paper'",
                    self.score)
        check_range(_non_negative(self.min_score_ratio) and self.min_score_ratio <= 1, "robust.min_score_ratio",
                    "a number in [0, 1]", self.min_score_ratio)
        check_range(_non_negative(self.evidence_alpha) and self.evidence_alpha < 1, "robust.evidence_alpha",
                    "a number in [0, 1)", self.evidence_alpha)


# --- the multi-session merge (deformap.multisession; docs/merge.md) -----------------------------------


JOINT_SOLVERS = ("gnc", "cycle-gate")
"""The joint graph's loop selections (``merge.joint_solver``)."""


@dataclass(frozen=True)
class MergeConfig(_Section):
    """``deformap merge``: what the joint graph of all sessions takes from each accepted pair and
    how it judges the loops (docs/merge.md). Whether a pair is accepted is the matcher's verdict
    (``whole_session``); the loop model is the matcher's (``robust.loop_sigma_xy_m``)."""

    PREFIX = "merge."
    min_loops: int = 30
    """The never-worse check drops a link of the joint graph with fewer than this many loops kept
    by GNC (:mod:`deformap.multisession.never_worse`)."""
    probability: float = 0.99
    """Chi-square probability (3 dof) of GNC's inlier bound on a loop's whitened residual in the
    joint graph."""
    max_loops: int = 500
    """At most this many loops per accepted pair go into the joint graph (evenly spread over the
    query's travel), so the joint solve stays small."""
    joint_solver: str = "gnc"
    """How the joint graph decides which loops to trust: ``"gnc"`` (GNC with truncated least
    squares) or ``"cycle-gate"`` (the pair cycles of each link, the variance factor and the
    residual gate of ``deformap solve``'s default, each accepted pair's loops as clusters);
    docs/solve.md measures both (:mod:`deformap.multisession.joint`)."""

    def __post_init__(self) -> None:
        self._check()
        for name in ("min_loops", "max_loops"):
            check_range(_positive_int(getattr(self, name)), self.PREFIX + name, "a positive integer", getattr(self, name))
        check_range(isinstance(self.probability, float) and _probability(self.probability), "merge.probability",
                    "a number in (0, 1)", self.probability)
        check_range(self.joint_solver in JOINT_SOLVERS, "merge.joint_solver", " or ".join(map(repr, JOINT_SOLVERS)),
                    self.joint_solver)


SECTIONS: dict[str, type] = {
    "retrieval": RetrievalConfig, "paper": PaperConfig, "odometry": OdometryNoise, "loops": LoopModel,
    "solver": SolverConfig, "pcm": PcmConfig, "gnc": GncConfig, "robust": RobustConfig, "merge": MergeConfig,
    "whole_session": WholeSessionParams,
}
"""Config's sections by field name; the nested ones of retrieval by theirs (:data:`_SUBSECTIONS`)."""
_SUBSECTIONS: dict[type, dict[str, type]] = {
    RetrievalConfig: {"ann": AnnConfig, "multihash": MultihashConfig, "sequence": SequenceConfig},
}


@dataclass(frozen=True)
class Config:
    """Parameters of retrieval, re-ranking, the merge and evaluation (module docstring).

    Distances are in metres, angles in radians. Defaults are the paper's values.
    """

    retrieval: RetrievalConfig = field(default_factory=RetrievalConfig)
    """Retrieval and its front-ends."""
    paper: PaperConfig = field(default_factory=PaperConfig)
    """The paper's preemptive re-ranking (K', M, T_p)."""
    match_radius_m: float = 10.0
    """D: correspondence and consistency threshold (metres)."""
    pose_spacing_m: float = 1.0
    """Down-sampling: about one pose per this many metres travelled."""
    loop_travel_m: float = 100.0
    """Two poses this far apart in travel distance (metres) that see the same place make a large loop."""
    top_x: tuple[int, ...] = (1, 2, 5, 10)
    """Evaluation depths: means over the top-X ranked hypotheses."""
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    """The odometry noise model (fractions of distance and turn, rad/m; docs/design.md, "Benchmark")."""
    loops: LoopModel = field(default_factory=LoopModel)
    """The loop model of the matching: position sigma 5 m, chosen by the loop-model study on the
    seed-1 synthetic build (docs/baselines.md: two views of one place are metres apart, and a
    tighter loop bends both maps onto them), heading sigma 0.5 rad."""
    solver: SolverConfig = field(default_factory=SolverConfig)
    """The merged pose graph's solver."""
    pcm: PcmConfig = field(default_factory=PcmConfig)
    gnc: GncConfig = field(default_factory=GncConfig)
    robust: RobustConfig = field(default_factory=RobustConfig)
    merge: MergeConfig = field(default_factory=MergeConfig)
    whole_session: WholeSessionParams = field(default_factory=WholeSessionParams)
    """Whole-session matching (docs/verdict.md): seeds along the whole query, the loop gate's
    heading check and the verdict (:class:`deformap.whole_params.WholeSessionParams`)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form parameters of optional components (a data source's), recorded with the rest."""

    def __post_init__(self) -> None:
        # Types first (integers that are not booleans, finite numbers, lists where lists are
        # meant), so the range checks never see a value of the wrong kind; sections check theirs.
        check_field_types(self)
        for name, kind in SECTIONS.items():
            value = getattr(self, name)
            if not isinstance(value, kind):
                raise ConfigError(f"config field '{name}': must be an object of {kind.__name__} fields, "
                                  f"got {value!r}")
        for kind, fields_ in ((OdometryNoise, ("translation_noise", "rotation_noise_per_m", "rotation_noise_fraction")),
                              (LoopModel, ("sigma_xy_m", "sigma_theta_rad"))):
            section = "odometry" if kind is OdometryNoise else "loops"
            check_field_types(getattr(self, section), section + ".")
            for name in fields_:
                value = getattr(getattr(self, section), name)
                ok = _non_negative(value) if kind is OdometryNoise else _positive(value)
                check_range(ok, f"{section}.{name}", "a non-negative number" if kind is OdometryNoise
                            else "a positive number", value)
        for name in ("match_radius_m", "pose_spacing_m", "loop_travel_m"):
            check_range(_positive(getattr(self, name)), name, "a positive number", getattr(self, name))
        check_range(bool(self.top_x) and all(_positive_int(x) for x in self.top_x), "top_x", "positive integers",
                    self.top_x)

    def robust_loop_model(self) -> LoopModel:
        """The robust method's loop model: the matching's with ``robust.loop_sigma_xy_m``."""
        return dataclasses.replace(self.loops, sigma_xy_m=float(self.robust.loop_sigma_xy_m))

    def to_dict(self) -> dict[str, Any]:
        """All parameters as a JSON-ready dict (sections as nested objects, tuples as lists)."""
        out = dataclasses.asdict(self)
        out["top_x"] = list(self.top_x)
        out["solver"]["handover"] = list(self.solver.handover)
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> Config:
        """Build a config from :meth:`to_dict` output, or from the flat keys of earlier versions
        (:data:`FLAT_KEYS`); unknown keys raise :class:`ConfigError`."""
        if not isinstance(values, dict):  # a result file's 'config' may hold anything
            raise ConfigError(f"config: expected an object of parameters, got {type(values).__name__}")
        return Config().replace(**values)

    def replace(self, **changes: Any) -> Config:
        """A copy with some fields changed (validated again).

        A section may be given whole (``retrieval=RetrievalConfig(...)``) or as an object of some
        of its fields (``robust={"solver": "gtsam"}``); a flat key of earlier versions
        (``robust_solver="gtsam"``, ``retrieval="exact"``) is read through :data:`FLAT_KEYS`.
        """
        nested: dict[str, Any] = {}
        for key, value in changes.items():
            for path, v in _to_paths(key, value):
                nested[path] = v
        return _apply(self, nested)


# --- flat keys of earlier versions ----------------------------------------------------------------

FLAT_KEYS: dict[str, str] = {
    **{k: f"retrieval.{k}" for k in ("pca_dim", "code_bits", "hamming_radius", "bucket_cap", "per_query", "seeds",
                                      "pca_power_iterations")},
    "retrieval": "retrieval.front_end",
    **{f"ann_{k}": f"retrieval.ann.{k}" for k in ("index", "candidates", "hnsw_m", "hnsw_ef_construction",
                                                   "hnsw_ef_search", "ivf_lists", "ivf_probe")},
    **{f"multihash_{k}": f"retrieval.multihash.{k}" for k in ("tables", "radius", "seed")},
    **{f"sequence_{k}": f"retrieval.sequence.{k}" for k in ("window", "normalise")},
    **{k: f"paper.{k}" for k in ("keep", "iterations", "inconsistency_m")},
    **{f"odometry_{k}": f"odometry.{k}" for k in ("translation_noise", "rotation_noise_per_m",
                                                  "rotation_noise_fraction")},
    "loop_sigma_xy_m": "loops.sigma_xy_m", "loop_sigma_theta_rad": "loops.sigma_theta_rad",
    "solver": "solver.kind", "solver_optimizer": "solver.optimizer", "solver_max_iterations": "solver.max_iterations",
    "solver_handover": "solver.handover",
    **{f"pcm_{k}": f"pcm.{k}" for k in ("probability", "cliques", "clique_budget")},
    **{f"gnc_{k}": f"gnc.{k}" for k in ("max_candidates", "inner_iterations", "skip_covered_seeds")},
    **{f"robust_{k}": f"robust.{k}" for k in ("consistency", "neighbourhood_cap", "neighbourhood_order",
                                              "residual_gate", "augment_rounds", "augment_radius_m", "grow_rounds",
                                              "loop_sigma_xy_m", "solver", "max_iterations", "accept_capped",
                                              "score", "distinct", "min_score_ratio", "evidence_alpha")},
    "robust_retrieval": "robust.front_end",
    **{f"merge_{k}": f"merge.{k}" for k in ("min_loops", "probability", "max_loops")},
}
"""Flat key of a config file written by an earlier version -> where it lives now (dotted path)."""

REMOVED_KEYS: dict[str, tuple[Any, str]] = {
    "robust_augment_rank": (0, "the guided pairs' rank test was never on"),
    "robust_augment_quantile": (1.0, "the guided pairs' bound is the largest distance of C"),
    "robust_loop_sigma_theta_rad": (None, "the robust method's heading sigma is loops.sigma_theta_rad"),
    "merge_joint_rounds": (0, "joint-level loop gathering made the merged map worse (docs/merge.md)"),
    **{key: (default, "the merge's pair is accepted by the matcher's verdict (whole_session), docs/merge.md")
       for key, default in (("merge_min_overlap_m", 100.0), ("merge_bin_loops", 3), ("merge_max_gap_m", 20.0),
                            ("merge_max_heading_rad", 0.15), ("merge_hypotheses", 10))},
    "merge_loop_sigma_xy_m": (1.0, "the merge's loop model is the matcher's (robust.loop_sigma_xy_m)"),
    "brute_force_retrieval": (False, "write {\"retrieval\": {\"front_end\": \"exact\"}}"),
}
"""Keys of knobs that were removed: the value each had by default (a file holding it is read,
the key dropped) and why, for the one-line error on any other value. A removed field of a
section is listed as ``<section>_<field>`` and read the same way in the nested form
(``{"merge": {"max_gap_m": 20.0}}``)."""


def _to_paths(key: str, value: Any) -> list[tuple[str, Any]]:
    """(dotted path, value) pairs of one ``replace`` / ``from_dict`` item."""
    if key in REMOVED_KEYS:
        default, why = REMOVED_KEYS[key]
        if value == default and type(value) is type(default):
            return []
        raise ConfigError(f"config field '{key}': removed ({why}), got {value!r}")
    if key in SECTIONS and isinstance(value, dict):
        return [path for k, v in value.items()
                for path in (_to_paths(f"{key}_{k}", v) if f"{key}_{k}" in REMOVED_KEYS else [(f"{key}.{k}", v)])]
    if key in SECTIONS and isinstance(value, SECTIONS[key]):
        return [(key, value)]
    if key in FLAT_KEYS:
        return [(FLAT_KEYS[key], value)]
    if key in {f.name for f in dataclasses.fields(Config)}:
        return [(key, value)]
    raise ConfigError(f"config: unknown field {key}")


def _apply(section: Any, changes: dict[str, Any], prefix: str = "") -> Any:
    """``section`` with the dotted ``changes`` applied, nested sections rebuilt (and validated)."""
    fields_ = {f.name for f in dataclasses.fields(section)}
    subsections = SECTIONS if isinstance(section, Config) else _SUBSECTIONS.get(type(section), {})
    direct: dict[str, Any] = {}
    deeper: dict[str, dict[str, Any]] = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        if head not in fields_:
            raise ConfigError(f"config: unknown field {prefix}{path}")
        if rest:
            deeper.setdefault(head, {})[rest] = value
        elif head in subsections and isinstance(value, dict):
            deeper.setdefault(head, {}).update(value)
        else:
            direct[head] = value
    for head, sub in deeper.items():
        base = direct.pop(head, getattr(section, head))
        if not dataclasses.is_dataclass(base):
            raise ConfigError(f"config field '{prefix}{head}': not a section, got {sub!r}")
        direct[head] = _apply(base, sub, f"{prefix}{head}.")
    for name in tuple_fields(type(section)):  # JSON lists -> tuples; anything else is left to the type check
        if isinstance(direct.get(name), list):
            direct[name] = tuple(direct[name])
    try:
        return dataclasses.replace(section, **direct)
    except TypeError as exc:  # a section's field given a value of another shape
        raise ConfigError(f"config: {prefix or 'top level'}: {exc}") from None
