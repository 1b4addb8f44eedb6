"""``robust``: deformable map matching that tells a true loop from a false one.

It keeps the paper's idea (merge the two maps at a correspondence, deform both with pose-graph
SLAM using further correspondences as loops) and replaces what makes the paper's ``multiple``
rank false hypotheses first: its constraint choice (the nearest unexplained pair, true or false)
and its score (pairs of C within D, which bending onto a false loop raises). For each seed:

1. **Support** (``robust_consistency``, :mod:`deformap.methods.robust.support`): the pairs of C
   pairwise consistent with the seed and with each other under both maps' odometry (the PCM cycle
   test, :mod:`deformap.consistency`), a large clique found by a spectral relaxation restricted
   to the seed's neighbourhood (``robust_neighbourhood_cap`` pairs, the best by retrieval
   distance: ``robust_neighbourhood_order``). All of them become loops at once,
   so the constraints are spread over the whole consistent overlap, not picked next to the seed.
2. **Solve** the merged pose graph from the seed's rigid alignment with those loops (a solve
   stopped by ``robust_max_iterations`` keeps its last iterate if that lowered the error:
   ``robust_accept_capped``), then the
   **residual gate** (``robust_residual_gate``, :mod:`deformap.methods.robust.loops`): loops the
   solution cannot satisfy within the chi-square bound are dropped and the graph solved again.
3. **Guided augmentation** (``robust_augment_rounds``): pairs of poses that the aligned
   hypothesis puts near each other and whose descriptors are close (beyond C) are added as loops,
   gated and solved again; this extends the deformation to the parts of the overlap C missed. A
   session matched against itself (:func:`deformap.maps.same_session`) gets none between poses
   ``loop_travel_m`` or less apart in travel (its neighbours, not its revisits).
4. **Growth along the aligned streets** (``robust_grow_rounds``). First the loops are split into
   stretches, one street driven by both each (:mod:`deformap.methods.robust.stretches`); a stretch
   other than the main one is kept only when the main one's map does not refute it, tested as one
   measurement (``robust_standing_stretches``), and the graph is solved again without the others.
   Then, per query pose, its best-scored pair of C that the solved map puts within D facing the same
   way joins as a loop, and the graph is solved and gated again, round after round until a round
   adds no loop. Each solve pulls the maps together a little beyond the loops it had, so on two
   whole sessions the alignment spreads along the shared street from the part the consistent loops
   covered to the rest of it. The loops before growth are the hypothesis's **evidence**
   (``Hypothesis.evidence``): grown loops are found given the alignment, so the verdict does not
   count them as evidence for it. On a whole session (more stretches of ``seed_stretch_m`` than
   seeds, :func:`deformap.methods.robust.seeds.seeds_along_query`) the retrieval's best seeds
   are mostly near-copies a few poses apart on one stretch: a seed that the merged map of a
   hypothesis grown to its fixed point (growth ended with no pair to add, not by a failed solve
   or the round cap) already puts within D is not grown again. A task cut around its overlap
   grows every seed, as the paper does (there a true seed can lie within D in a false
   hypothesis's map; docs/sessions.md, "Near-copies of a seed").
5. **Score** (``robust_score``): the loops the hypothesis holds after the gate, i.e. how much of
   the overlap agrees with it under the odometry; hypotheses are ranked by it, each constraint set
   once (``robust_distinct``), and those far below the best are dropped
   (``robust_min_score_ratio``); a hypothesis that a better one outweighs on the loops where
   the two disagree is not a plausible alternative and is dropped (``robust_evidence_alpha``,
   :mod:`deformap.methods.robust.rank`).

The loop model of the test and the solves can be set apart from the paper's
(``robust_loop_sigma_xy_m``, ``robust_loop_sigma_theta_rad``). Every ingredient is a config field
so it can be switched off and measured; docs/robust.md has the ablation. Deterministic: no
random draws; ties go to seed order.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap import scoring
from deformap.config import Config
from deformap.consistency import chain_covariance, threshold
from deformap.geometry import se2
from deformap.hypotheses import (CHILD, SEED, CorrespondenceSet, Hypothesis, frozen_array, pair_codes, rigid_poses,
                                 score_merged)
from deformap.maps import Map, same_session
from deformap.methods.registry import register_method
from deformap.methods.result import RankedHypotheses
from deformap.methods.robust.loops import DescriptorDistances, gate, guided_pairs
from deformap.methods.robust.rank import plausible
from deformap.methods.robust.seeds import covering_seeds, seeds_along_query
from deformap.methods.robust.support import SupportTests, seed_support
from deformap.methods.robust.stretches import (Chain, information_factors, middle_loops, odometry_graph,
                                               relative_pose_tests, stretch_labels)
from deformap.methods.robust.verdict import (Appearance, VerdictRule, facing_same_way, judge, loop_heading_tolerance,
                                             supported_stretch_m)
from deformap.methods.run_state import CheckedCorrespondences
from deformap.posegraph import MergedPoseGraph, SolveOutcome

GATE_ROUNDS = 1
"""Most re-solves of the residual gate after one solve (each drops every loop over the bound);
docs/robust.md has the measurement behind it."""


def loop_model(config: Config) -> Config:
    """The config the robust method tests and solves with: its own solver, iteration cap, line
    search and loop model (:meth:`deformap.config.Config.robust_loop_model`)."""
    solver = config.solver.replace(kind=config.robust.solver, max_iterations=int(config.robust.max_iterations),
                                   line_search=bool(config.robust.line_search))
    return config.replace(solver=solver, loops=config.robust_loop_model())


@dataclass(frozen=True)
class _Rigid:
    """A seed's rigid alignment (:func:`deformap.hypotheses.rigid_poses`: the query moved so pose
    q lands on pose r, the reference as it is), without the paper's score that
    :func:`deformap.hypotheses.rigid_seed` adds."""

    merged_query: NDArray[np.float64]
    merged_reference: NDArray[np.float64]
    seed_pair: tuple[int, int]
    seed_distance: float

    @classmethod
    def of(cls, query: Map, reference: Map, seed: tuple[int, int], seed_distance: float) -> _Rigid:
        return cls(*rigid_poses(query, reference, seed), seed, float(seed_distance))


@dataclass
class _State:
    """One hypothesis while it grows: its loops (which of them must stay), poses and solution."""

    loops: NDArray[np.int64]
    keep: NDArray[np.bool_]
    merged_query: NDArray[np.float64]
    merged_reference: NDArray[np.float64]
    values: object | None
    solved: bool = False
    iterations: int = 0
    seconds: float = 0.0
    evidence: NDArray[np.int64] | None = None
    """The loops before growth along the aligned streets (None until grown): the evidence."""
    settled: bool = False
    """Growth ended at a fixed point: its map put no further pair of C within D, or its new loops
    only filled in stretches it held (not a failed solve, not ``robust.grow_rounds`` run out)."""


class _Task:
    """What every seed of one run shares: C, the chains, the graph, the descriptor distances."""

    def __init__(self, query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config) -> None:
        self.query, self.reference, self.config = query, reference, config
        self.model = loop_model(config)
        self.loops = self.model.loops
        c = CheckedCorrespondences(retrieval, query, reference, config)
        # Seeds from along the whole query, ranked by their local support (robust.seeds).
        whole = config.whole_session
        top = _indices_of(c.seeds, c.pairs, len(reference))
        self.along_query = seeds_along_query(query.poses, max(config.retrieval.seeds, 0 if top is None else top.size),
                                             whole.seed_stretch_m)
        """A whole session (more stretches than seeds): seeds from along the query, near-copies skipped."""
        if top is not None:
            chosen = covering_seeds(query.poses, reference.poses, c.pairs, top, config.retrieval.seeds,
                                    whole.seed_stretch_m, whole.seed_window_m, config.match_radius_m,
                                    config.robust.min_score_ratio)
            c.seeds, c.seed_distances = c.pairs[chosen], np.asarray(c.distances, dtype=np.float64)[chosen]
        self.seeds, self.seed_distances = c.seeds, c.seed_distances
        self.top_seeds = int(top.size) if top is not None else int(c.seeds.shape[0])
        """How many of :attr:`seeds` are the retrieval's own (the rest come from along the query)."""
        # Seeds are normally the first pairs of C; one that is not gets appended so that every
        # seed has an index into the pairs the support is drawn from.
        codes = pair_codes(c.pairs, len(reference))
        missing = ~np.isin(pair_codes(c.seeds, len(reference)), codes)
        self.c_size = c.pairs.shape[0]
        self.pairs = np.vstack([c.pairs, c.seeds[missing]]).astype(np.int64)
        self.codes = pair_codes(self.pairs, len(reference))
        # Retrieval's order of the pairs (lower: better) for a capped neighbourhood; an appended
        # seed ranks first (it is always kept anyway).
        self.rank = np.concatenate([np.asarray(c.distances, dtype=np.float64),
                                    np.full(int(missing.sum()), -np.inf)])
        self.chains = (chain_covariance(query), chain_covariance(reference))
        self.tests = SupportTests(self.chains, self.pairs, self.model) if config.robust.consistency else None
        self.bound = threshold(self.model)
        self.max_heading = loop_heading_tolerance(query, reference, config)
        """How far apart (rad) a loop's two poses may face in a solved map (gate and growth)."""
        self.graph = MergedPoseGraph(query, reference, self.model)
        self.self_pair = same_session(query, reference)
        """A session against itself: its guided loops skip poses ``loop_travel_m`` or less apart in travel."""
        self.descriptors = DescriptorDistances(query, reference, config.loop_travel_m if self.self_pair else None,
                                               getattr(retrieval, "l2_grid", None))
        self.query_travel = se2.travel_distance(query.poses)
        self.reference_travel = se2.travel_distance(reference.poses)
        self._odometry_graph: object | None = None
        """Both maps' odometry factors for the stretch test, built on first use."""
        # The augmentation's bound is in descriptor units: C's plain L2 distances, not the order
        # scores of a front-end such as ``sequence`` (window means, contrast-normalised).
        l2 = getattr(retrieval, "l2_distances", None)
        l2 = c.distances if l2 is None else np.asarray(l2, dtype=np.float64).reshape(-1)
        self.max_descriptor_distance = float(l2.max()) if l2.size else 0.0

    def seed_index(self, seed: NDArray[np.int64]) -> int:
        code = int(seed[0]) * len(self.reference) + int(seed[1])
        return int(np.flatnonzero(self.codes == code)[0])

    def support(self, seed_index: int, rigid: _Rigid) -> NDArray[np.int64]:
        """Indices into :attr:`pairs` of the seed's loops before solving."""
        if self.config.robust.consistency:
            rank = self.rank if self.config.robust.neighbourhood_order == "score" else None
            spread = self.config.robust.spread_neighbourhood and self.along_query
            return seed_support(self.query, self.reference, self.chains, self.pairs, seed_index, self.model,
                                self.config.robust.neighbourhood_cap, self.tests, rank, spread)
        within = scoring.consistent(rigid.merged_query, rigid.merged_reference, self.pairs, self.config.match_radius_m)
        within[seed_index] = True
        return np.flatnonzero(within)

    def solve(self, state: _State, loops: NDArray[np.int64], keep: NDArray[np.bool_]) -> _State:
        """``state`` re-solved with ``loops`` (then gated); on a failed first solve, ``state``
        unchanged; on a failed re-solve, the last solution with the loops it satisfies."""
        initial = self._initial(state)
        for round_ in range(GATE_ROUNDS + 1):
            step = self._solve_and_gate(state, loops, keep, initial)
            if step is None:
                return state
            state, ok, capped = step
            if ok.all():
                break
            # Until a re-solve succeeds (or none is left after an accepted iterate) the hypothesis
            # holds only the loops this solution satisfies: a solve that fought its loops, false
            # ones above all, must not score them.
            gated = dataclasses.replace(state, loops=loops[ok], keep=keep[ok])
            if capped or round_ < GATE_ROUNDS:
                state = gated
            if round_ == GATE_ROUNDS:
                break
            loops, keep, initial = loops[ok], keep[ok], state.values
        return state

    def _initial(self, state: _State) -> object:
        """Initial values of the merged graph: ``state``'s solution, else its merged poses."""
        if state.values is not None:
            return state.values
        return self.graph.values_from_poses(state.merged_query, state.merged_reference)

    def _solve_and_gate(self, state: _State, loops: NDArray[np.int64], keep: NDArray[np.bool_],
                        initial: object) -> tuple[_State, NDArray[np.bool_], bool] | None:
        """One solve of the merged graph with ``loops`` from ``initial``: the solved state (all of
        ``loops``), the gate's mask over them (all True without ``robust.residual_gate``) and
        whether the solve was stopped by the iteration cap; None when the solve failed."""
        cfg, graph = self.config, self.graph
        outcome = graph.solve(loops, initial)
        values, capped = outcome.values, False
        if values is None and cfg.robust.accept_capped and _improved(outcome):
            values, capped = outcome.last, True  # stopped by the cap, not failed: gated by the caller
        if values is None:
            return None
        mq, mr = graph.poses_from_values(values)
        solved = _State(loops, keep, mq, mr, values, True, state.iterations + outcome.iterations,
                        state.seconds + outcome.seconds, state.evidence)
        if not cfg.robust.residual_gate:
            return solved, np.ones(loops.shape[0], dtype=bool), capped
        ok = gate(mq, mr, loops, keep, self.loops, self.bound)
        # An identity loop between poses facing different ways (a crossing, a corner) passes
        # the chi-square bound under the loose heading sigma and turns both maps: dropped.
        ok &= facing_same_way(mq, mr, loops, self.max_heading) | keep
        return solved, ok, capped

    def grow(self, seed_index: int, rigid: _Rigid, support: NDArray[np.int64]) -> _State:
        """The hypothesis of one seed: support loops solved and gated, guided augmentation, the
        stretch test (:meth:`standing_stretches`), then growth (:meth:`grow_along_streets`)."""
        seed_code = self.codes[seed_index]
        loops = self.pairs[support]
        state = _State(loops=loops, keep=self.codes[support] == seed_code, merged_query=np.asarray(rigid.merged_query),
                       merged_reference=np.asarray(rigid.merged_reference), values=None)
        if loops.shape[0] > 1:  # a lone seed's rigid alignment is already its graph's optimum
            state = self.solve(state, loops, state.keep)
        for _ in range(self.config.robust.augment_rounds):
            guided = guided_pairs(state.merged_query, state.merged_reference, self.descriptors,
                                  self.config.robust.augment_radius_m, self.max_descriptor_distance)
            # The union of both, sorted by (q, r): as np.unique(..., axis=0), through the pairs' codes.
            size = len(self.reference)
            codes = np.unique(np.concatenate([pair_codes(state.loops, size), pair_codes(guided, size)]))
            merged = np.column_stack([codes // size, codes % size])
            if merged.shape[0] == state.loops.shape[0]:
                break  # nothing new: the next rounds would repeat this one
            state = self.solve(state, merged, codes == seed_code)
        if self.config.robust.standing_stretches:
            state = self.standing_stretches(state)
        return self.grow_along_streets(state)

    def standing_stretches(self, state: _State) -> _State:
        """``state`` with the loops of its main stretch and of the other stretches the main one's
        map does not refute (:mod:`deformap.methods.robust.stretches`): the graph solved and gated
        with the main stretch alone (the core), each other stretch's middle loop tested as one
        measurement against its covariance in the core graph plus the loop noise, within the
        residual gate's chi-square bound; then solved and gated again with the main stretch and
        the stretches that passed. The test's loops (in the core graph's information and as the
        measurement's noise) take the matching's loop model (``loops``, 5 m: how far apart a true
        correspondence's two poses can be; robust's own 1 m is the sigma its solves pull with, and
        under it true stretches of the NCLT GPS tasks failed, docs/robust.md). Unchanged when
        every stretch passes, when there is one, or when the core solve fails or keeps no loop.
        The seed's loop goes with its stretch: a hypothesis is its loops."""
        loops = state.loops
        if loops.shape[0] < 2:
            return state
        labels = stretch_labels(self.query_travel[loops[:, 0]], self.reference_travel[loops[:, 1]],
                                self.config.whole_session.max_gap_m)
        if labels.max() == 0:
            return state
        main = labels == 0
        core = self.solve(state, loops[main], state.keep[main])
        if core is state or core.loops.shape[0] == 0:
            return state  # no core map to test against (failed, or its gate left no loop to tie the maps)
        size_q = len(self.query)
        if self._odometry_graph is None:
            self._odometry_graph = odometry_graph([Chain(self.query.odometry, self.query.odometry_cov, 0),
                                                   Chain(self.reference.odometry, self.reference.odometry_cov, size_q)],
                                                  [size_q])
        poses = np.vstack([core.merged_query, core.merged_reference])
        factors = information_factors(self._odometry_graph, poses, core.loops + np.array([0, size_q]),
                                      self.config.loops)
        middles = middle_loops(loops, labels, self.query_travel) + np.array([0, size_q])
        chi2, _, sigma = relative_pose_tests(factors, poses, middles, self.config.loops)
        standing = chi2 <= self.bound
        if self.config.robust.far_stretches_stand_alone and self.along_query:
            standing &= self._placed_or_long(loops, labels, sigma)
        passes = np.concatenate([[True], standing])
        ok = passes[labels]
        if ok.all():
            return state
        return self.solve(core, loops[ok], state.keep[ok])

    def _placed_or_long(self, loops: NDArray[np.int64], labels: NDArray[np.int64],
                        sigma: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(S,) per stretch 1 .. S of ``labels``: whether the main stretch's map places its middle
        loop within D (``sigma``: the test's position standard deviation, m, of which the loop
        noise's part is taken out) or the stretch covers ``whole_session.min_overlap_m`` of the
        query's travel on its own (``robust.far_stretches_stand_alone``)."""
        loop_cov = self.config.loops.covariance()
        placed = np.sqrt(np.maximum(sigma**2 - (loop_cov[0, 0] + loop_cov[1, 1]), 0.0)) <= self.config.match_radius_m
        params = self.config.whole_session
        long = np.array([supported_stretch_m(self.query.poses, np.unique(loops[labels == k, 0]),
                                             self.config.match_radius_m, params.bin_loops,
                                             params.max_gap_m) >= params.min_overlap_m
                         for k in range(1, int(labels.max()) + 1)], dtype=bool)
        return placed | long

    def grow_along_streets(self, state: _State) -> _State:
        """Growth (module docstring, step 4): rounds of :meth:`along_street` pairs joined as loops,
        solved and gated, until a round adds none, a solve fails or ``robust.grow_rounds`` ran.
        The loops before the first round are kept as the hypothesis's evidence. The seed's loop is
        no longer protected from the gate: grown, the hypothesis is its loops, and a seed its own
        grown map cannot satisfy (a false seed whose clique held true loops) is dropped.

        A round solves once: the loops its gate drops leave the hypothesis, and the next round's
        solve (with the loops it keeps and the new ones) is the re-solve without them. Only the
        last round's drops get a re-solve of their own (:meth:`solve`), so that the hypothesis is
        always a solution of exactly its loops."""
        state = dataclasses.replace(state, evidence=state.loops)
        state, settled = self._grow_rounds(state, self.config.robust.grow_rounds, self.along_street)
        return dataclasses.replace(state, settled=settled)

    def fill_beyond_c(self, state: _State) -> _State:
        """Growth beyond C (``robust.fill_rounds``): the rounds of :meth:`grow_along_streets`
        with, as each round's candidates, the reference pose ``state``'s solved map puts within D
        facing the same way whose descriptor is nearest (if at most C's largest L2 distance), for
        each query pose holding no loop. The evidence stays as it was (loops found given the
        alignment are no evidence for it)."""
        def beyond_c(current: _State) -> NDArray[np.int64]:
            if current.merged_query is None or current.merged_reference is None:
                return np.zeros((0, 2), dtype=np.int64)
            add = guided_pairs(current.merged_query, current.merged_reference, self.descriptors,
                               self.config.match_radius_m, self.max_descriptor_distance, self.max_heading)
            return add[~np.isin(add[:, 0], current.loops[:, 0])]

        return self._grow_rounds(state, self.config.robust.fill_rounds, beyond_c)[0]

    def _grow_rounds(self, state: _State, rounds: int, candidates: Callable[[_State], NDArray[np.int64]]
                     ) -> tuple[_State, bool]:
        """At most ``rounds`` rounds: ``candidates(state)``'s (k, 2) pairs not yet held join the
        loops, solved and gated once per round (:meth:`grow_along_streets`), and whether it settled:
        a round added none, or its new loops only filled in bins of D the loops held (False when a
        solve failed or the rounds ran out)."""
        size = len(self.reference)
        pending = False  # state's poses are a solve with loops its gate dropped since
        settled = False
        for _ in range(rounds):
            have = pair_codes(state.loops, size)
            add = pair_codes(candidates(state), size)
            add = add[~np.isin(add, have)]
            if add.size == 0:
                settled = True
                break  # converged: no further pair to join
            spreads = bool(np.setdiff1d(self._travel_bins(add // size), self._travel_bins(state.loops[:, 0])).size)
            codes = np.unique(np.concatenate([have, add]))
            loops = np.column_stack([codes // size, codes % size])
            step = self._solve_and_gate(state, loops, np.zeros(codes.size, dtype=bool), self._initial(state))
            if step is None:
                break  # the solve failed: the hypothesis stays as it was
            grown, ok, _ = step
            pending = not ok.all()
            state = dataclasses.replace(grown, loops=loops[ok], keep=grown.keep[ok]) if pending else grown
            if not spreads:
                settled = True
                break  # the new loops only filled in stretches it held: the alignment did not spread
        return (self.solve(state, state.loops, state.keep) if pending else state), settled

    def _travel_bins(self, query_indices: NDArray[np.int64]) -> NDArray[np.int64]:
        """The distinct bins of D (``match_radius_m``) of the query's travel holding these poses."""
        return np.unique(np.floor(self.query_travel[np.asarray(query_indices, dtype=np.int64)]
                                  / self.config.match_radius_m).astype(np.int64))

    def along_street(self, state: _State) -> NDArray[np.int64]:
        """(k, 2) pairs (q, r) of C: per query pose, its best-scored pair that ``state``'s solved
        map puts within D (``match_radius_m``) facing the same way (:attr:`max_heading`);
        C is sorted by retrieval score, best first."""
        c = self.pairs[: self.c_size]
        near = scoring.consistent(state.merged_query, state.merged_reference, c, self.config.match_radius_m)
        near &= facing_same_way(state.merged_query, state.merged_reference, c, self.max_heading)
        rows = np.flatnonzero(near)
        _, first = np.unique(c[rows, 0], return_index=True)
        return c[rows[first]]

    def score(self, state: _State) -> int:
        how = self.config.robust.score
        if how == "loops":
            return int(state.loops.shape[0])
        if how == "support":
            return int(np.isin(pair_codes(state.loops, len(self.reference)), self.codes[: self.c_size]).sum())
        return scoring.consistency_score(state.merged_query, state.merged_reference, self.pairs[: self.c_size],
                                         self.config.match_radius_m)


def _holds(h: Hypothesis, seed: NDArray[np.int64], radius_m: float) -> bool:
    """True when the seed pair's two poses lie within ``radius_m`` in ``h``'s merged map."""
    if h.merged_query is None or h.merged_reference is None:
        return False
    return bool(scoring.consistent(h.merged_query, h.merged_reference, np.asarray(seed).reshape(1, 2), radius_m)[0])


def _indices_of(seeds: NDArray[np.int64], pairs: NDArray[np.int64], reference_size: int) -> NDArray[np.int64] | None:
    """Indices into ``pairs`` of ``seeds`` (first occurrence), or None when a seed is not a pair
    of C (a hand-made retrieval result: its seeds are then taken as they are)."""
    codes = pair_codes(pairs, reference_size)
    wanted = pair_codes(seeds, reference_size)
    order = np.argsort(codes, kind="stable")
    at = np.searchsorted(codes[order], wanted)
    if wanted.size and (at.max() >= codes.size or not np.array_equal(codes[order][at], wanted)):
        return None
    return order[at].astype(np.int64)


def _improved(outcome: SolveOutcome) -> bool:
    """True for a solve stopped by the iteration cap whose last iterate has a finite error below
    the initial one (Gauss-Newton's steps reduced the error; it had not settled yet)."""
    return (outcome.last is not None and bool(np.isfinite(outcome.final_error))
            and outcome.final_error < outcome.initial_error)


def robust_front_end(config: Config) -> str:
    """The retrieval front-end ``robust`` runs on: ``robust_retrieval``, else the configured one."""
    return config.robust.front_end if config.robust.front_end is not None else config.retrieval.front_end


@register_method("robust", "consistent loops per seed (PCM test), residual gate and guided augmentation; "
                           "ranked by the loops each hypothesis holds, on its own front-end robust_retrieval "
                           "(deformap's own method)", front_end=robust_front_end)
def robust(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """Rank hypotheses grown from each seed with pairwise-consistent loops (module docstring)."""
    config = config or Config()
    started = time.perf_counter()
    task = _Task(query, reference, retrieval, config)
    seen_supports: set[bytes] = set()
    seen_loops: set[bytes] = set()
    made: list[tuple[int, Hypothesis]] = []
    states: dict[int, tuple[_Rigid, _State]] = {}
    settled: list[Hypothesis] = []
    for k, (seed, seed_distance) in enumerate(zip(task.seeds, task.seed_distances.tolist())):
        if k >= task.top_seeds and any(_holds(h, seed, config.match_radius_m) for _, h in made):
            continue  # a seed from along the query that a grown hypothesis already explains
        if task.along_query and any(_holds(h, seed, config.match_radius_m) for h in settled):
            continue  # on a whole session, a near-copy of a seed whose hypothesis grew to its fixed point
        seed_index = task.seed_index(seed)
        rigid = _Rigid.of(query, reference, (int(seed[0]), int(seed[1])), seed_distance)
        support = task.support(seed_index, rigid)
        key = np.sort(task.codes[support]).tobytes()
        if config.robust.distinct and key in seen_supports:
            continue  # a second seed of one consistent set: the same hypothesis again
        seen_supports.add(key)
        state = task.grow(seed_index, rigid, support)
        loops_key = np.sort(pair_codes(state.loops, len(reference))).tobytes()
        if config.robust.distinct and loops_key in seen_loops:
            continue
        seen_loops.add(loops_key)
        if config.robust.fill_rounds:
            states[len(made)] = (rigid, state)  # growth beyond C starts from the rank 1's state
        made.append((task.score(state), _hypothesis(len(made), rigid, state, task)))
        if state.settled:
            settled.append(made[-1][1])
    best = max((s for s, _ in made), default=0)
    kept = [(s, h) for s, h in made if s >= config.robust.min_score_ratio * best]
    ranked = [h for _, h in sorted(kept, key=lambda sh: (-sh[0], sh[1].index))]
    ranked = [ranked[i] for i in plausible(ranked, config.robust.evidence_alpha, config.match_radius_m)]
    if ranked and config.robust.fill_rounds and task.along_query and _matched(query, reference, ranked, retrieval, config):
        # Two whole sessions that match: the answer grows along its streets beyond C too.
        rigid, state = states[ranked[0].index]
        filled = _hypothesis(ranked[0].index, rigid, task.fill_beyond_c(state), task)
        ranked[0] = dataclasses.replace(filled, score=ranked[0].score)
    return RankedHypotheses(method="robust", hypotheses=tuple(ranked), solves=task.graph.solves,
                            solve_seconds=task.graph.solve_seconds, seconds=time.perf_counter() - started,
                            seeds=frozen_array(task.seeds, np.int64))


def _matched(query: Map, reference: Map, ranked: list[Hypothesis], retrieval: CorrespondenceSet,
             config: Config) -> bool:
    """Whether ``deformap match``'s verdict on these ranked hypotheses is "match"."""
    return judge(query.poses, reference.poses, ranked, retrieval.pairs, VerdictRule.for_maps(query, reference, config),
                 Appearance.of(query, reference, getattr(retrieval, "l2_grid", None))).matched


def _hypothesis(index: int, rigid: _Rigid, state: _State, task: _Task) -> Hypothesis:
    """The output record of one grown hypothesis (its score is the ranking score)."""
    c = task.pairs[: task.c_size]
    _, corr = score_merged(state.merged_query, state.merged_reference, c, task.config)
    return Hypothesis(
        index=index, constraints=frozen_array(state.loops, np.int64), merged_query=frozen_array(state.merged_query, np.float64),
        merged_reference=frozen_array(state.merged_reference, np.float64), correspondences=frozen_array(corr, np.int64),
        score=task.score(state), seed_pair=rigid.seed_pair, seed_distance=rigid.seed_distance,
        origin=CHILD if state.solved else SEED, generation=1 if state.solved else 0,
        solve_iterations=state.iterations, solve_seconds=state.seconds,
        evidence=None if state.evidence is None else frozen_array(state.evidence, np.int64),
    )


@register_method("robust-configured", "the robust method on the configured retrieval front-end (the one the "
                                      "paper's methods use) instead of its own robust_retrieval")
def robust_configured(query: Map, reference: Map, retrieval: CorrespondenceSet,
                      config: Config | None = None) -> RankedHypotheses:
    """:func:`robust` on the correspondences of the configured front-end (the benchmark runs both)."""
    return dataclasses.replace(robust(query, reference, retrieval, config), method="robust-configured")
