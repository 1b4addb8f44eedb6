"""The parameters of ``deformap solve`` (docs/solve.md gives the measurement behind each default)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from deformap.errors import ConfigError


@dataclass(frozen=True)
class SolveParams:
    """Parameters of the 2-D pose-graph methods. Every test is a chi-square bound at ``probability``
    on a squared Mahalanobis norm under the file's own information matrices (3 dof)."""

    probability: float = 0.99
    """Probability (0 < p < 1) of every chi-square bound: the odometry- and pair-cycle tests, the
    residual gate of ``cycle-gate`` and GNC's inlier threshold."""
    window: int = 50
    """``cycle-gate``: two loops are tested against each other when their first ends and their
    second ends are each at most this many poses apart (short cycles through precise odometry)."""
    drop_fraction: float = 0.5
    """``cycle-gate``: each gate round drops the failing loops of every cluster holding a loop whose
    squared residual is at least this fraction (0 < f <= 1) of the worst one's: the worst clusters
    first, so a bent map does not condemn the true loops it bent."""
    readmit_rounds: int = 5
    """``cycle-gate``: rounds of re-admitting every loop that passes the gate at the solution."""
    max_iterations: int = 100
    """Levenberg-Marquardt iterations of one least-squares solve (and of each GNC step)."""
    clique_budget: int = 5_000
    """``pcm``: maximal cliques its exact search may enumerate before it takes the greedy clique."""
    dcs_phi: float = 1.0
    """``dcs``: the kernel parameter Φ of dynamic covariance scaling (Agarwal et al., ICRA 2013;
    gtsam's default)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.probability, float) and 0.0 < self.probability < 1.0):
            raise ConfigError(f"config field 'solve.probability': must be a number in (0, 1), got {self.probability!r}")
        if not (isinstance(self.drop_fraction, (int, float)) and 0.0 < self.drop_fraction <= 1.0):
            raise ConfigError(f"config field 'solve.drop_fraction': must be a number in (0, 1], got {self.drop_fraction!r}")
        if not (isinstance(self.dcs_phi, (int, float)) and self.dcs_phi > 0):
            raise ConfigError(f"config field 'solve.dcs_phi': must be a positive number, got {self.dcs_phi!r}")
        for name, low in (("window", 1), ("readmit_rounds", 0), ("max_iterations", 1), ("clique_budget", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"config field 'solve.{name}': must be an integer >= {low}, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """All parameters as a JSON-ready dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Any) -> SolveParams:
        """Parameters from :meth:`to_dict` output; unknown keys raise :class:`ConfigError`."""
        if not isinstance(values, dict):
            raise ConfigError(f"config field 'solve': expected an object of parameters, got {type(values).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"config field 'solve': unknown field(s) {', '.join(unknown)}")
        values = dict(values)
        if isinstance(values.get("probability"), int) and not isinstance(values.get("probability"), bool):
            values["probability"] = float(values["probability"])
        return cls(**values)
