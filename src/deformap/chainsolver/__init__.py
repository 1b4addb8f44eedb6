"""An exact Gauss-Newton solver for the merged pose graph that exploits its shape: two odometry
chains joined by a few loop factors (docs/rerank.md, "The chain solver").

It minimises the same cost as the gtsam graph of :mod:`deformap.posegraph` (gtsam's
``BetweenFactorPose2`` and ``PriorFactorPose2`` errors, ``Log(z⁻¹ ⊕ x_i⁻¹ ⊕ x_j)`` whitened by each
factor's covariance) with the same iteration and stopping rules, but solves each Gauss-Newton
step in time linear in the poses and cubic only in the number of loop endpoints:

1. **Free ends are exact.** Poses of a chain before its first or after its last loop endpoint (and
   the reference poses before its first endpoint, held only by the gauge prior) are touched by
   odometry alone, so at the optimum their odometry residuals are zero: they are the dead
   reckoning of their chain from the nearest endpoint. Only the *core* between a chain's first and
   last endpoint is iterated; the ends are recomposed once at the end, and a final rigid motion
   puts reference pose 0 on its prior (the cost is invariant under rigid motions, so the prior's
   residual is zero at the optimum).
2. **Segments are eliminated exactly in each linearised step.** Between two consecutive endpoints
   of a chain the linearised odometry residuals ``r_k = J_r(e_k)⁻¹ (δ_{k+1} - Ad(h_k⁻¹) δ_k) + e_k``
   chain the increments: ``δ_m = Ad(x_m⁻¹ x_a) δ_a + Σ_{k<m} Ad(x_m⁻¹ x_{k+1}) J_r(e_k) (r_k - e_k)``.
   Minimising the segment's cost for given end increments ``δ_a, δ_b`` is a least-norm problem
   with one 3-vector constraint; it leaves one effective factor on ``(δ_a, δ_b)``: residual
   ``δ_b - Ad(x_b⁻¹ x_a) δ_a + Σ G_k e_k`` with covariance ``Σ G_k Σ_k G_kᵀ``,
   ``G_k = Ad(x_b⁻¹ x_{k+1}) J_r(e_k)``. Every sum is a vectorised reduction over the steps.
3. The endpoint increments come from one Cholesky of ``3·(endpoints - 1)`` unknowns (the
   first reference endpoint is held fixed: the gauge): dense for small systems, banded for large
   ones (their endpoint blocks ordered along the overlap by reverse Cuthill-McKee, so each couples
   only to near neighbours; sparse LU when the band is too wide), the segment interiors from the
   same formula (a cumulative sum), and each pose is retracted by ``x ⊕ Exp(δ)`` as gtsam does.

Nothing is approximated: each step is the Gauss-Newton step of the full graph. The solver reports
a numerical failure (a non-positive-definite reduced system, a non-finite value) instead of
raising, so :class:`deformap.posegraph.MergedPoseGraph` can hand the solve to gtsam.
"""

from deformap.chainsolver.solver import ChainOutcome, ChainSolver, ChainValues

__all__ = ["ChainOutcome", "ChainSolver", "ChainValues"]
