"""Many sessions into one map (``deformap merge``, docs/merge.md).

Every selected ordered pair of sessions and every session with itself is matched as an
independent job by the one matching pipeline (:mod:`~deformap.multisession.plan`,
:mod:`~deformap.multisession.pairjob`, :func:`deformap.matching.match`), whose verdict accepts or
rejects it, and one joint pose graph of all sessions is solved robustly with GNC
(:mod:`~deformap.multisession.joint`). The jobs run on any executor: a process pool or a Dask
cluster (:mod:`deformap.scheduling`).
"""

from deformap.multisession.align import ate_m, merged_ate_m
from deformap.multisession.joint import JointSolution, Link, solve_joint
from deformap.multisession.plan import PairJob, Session, plan_pairs
from deformap.multisession.run import MergeSummary, merge

__all__ = ["JointSolution", "Link", "MergeSummary", "PairJob", "Session", "ate_m", "merge",
           "merged_ate_m", "plan_pairs", "solve_joint"]
