"""``robust``, deformap's own method, as a package: the method and its ranking
(:mod:`~deformap.methods.robust.method`), each seed's support of pairwise-consistent pairs
(:mod:`~deformap.methods.robust.support`), the residual gate and guided augmentation of its loops
(:mod:`~deformap.methods.robust.loops`) and the sign test between hypotheses
(:mod:`~deformap.methods.robust.rank`). docs/robust.md describes it; its parameters are
:class:`deformap.config.RobustConfig`.
"""

from deformap.methods.robust.method import loop_model, robust, robust_configured, robust_front_end

__all__ = ["loop_model", "robust", "robust_configured", "robust_front_end"]
