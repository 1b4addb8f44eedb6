"""The closed sets of names used across the package, each defined once as an enum.

Each is a ``str`` enum, so its members compare equal to (and are written to JSON as) their plain
string values, which is what config files, manifests and result files hold. Open sets, which
grow by registration, are registries instead: methods (:mod:`deformap.methods.registry`),
retrieval front-ends (:mod:`deformap.retrieval.registry`), benchmark data sources
(:mod:`deformap.experiment.sources`).

>>> Scenario("precise") is Scenario.PRECISE, Scenario.PRECISE == "precise"
(True, True)
>>> names(Optimizer)
('gauss-newton', 'levenberg-marquardt')
"""

from __future__ import annotations

from enum import Enum


class Scenario(str, Enum):
    """The benchmark's two scenarios (the paper's Tables C and D)."""

    UNCERTAIN = "uncertain"
    """Both maps from noisy odometry."""
    PRECISE = "precise"
    """The reference map from ground truth, the query from noisy odometry."""


class Origin(str, Enum):
    """How a hypothesis was made."""

    SEED = "seed"
    """A rigid alignment on one seed pair."""
    CHILD = "child"
    """Its parent plus one loop constraint, solved."""


class Optimizer(str, Enum):
    """Nonlinear least-squares optimizer of the merged pose graph (``Config.solver_optimizer``)."""

    GAUSS_NEWTON = "gauss-newton"
    LEVENBERG_MARQUARDT = "levenberg-marquardt"


class Solver(str, Enum):
    """Solver of the merged pose graph (``Config.solver``)."""

    CHAIN = "chain"
    """Our exact solver exploiting the two odometry chains."""
    GTSAM = "gtsam"
    """gtsam's general sparse solver."""


class Handover(str, Enum):
    """Chain-solver outcomes that may be solved again by gtsam (``Config.solver_handover``)."""

    DIVERGED = "diverged"
    MAX_ITERATIONS = "max-iterations"


def names(kind: type[Enum]) -> tuple[str, ...]:
    """The string values of an enum's members, in definition order."""
    return tuple(member.value for member in kind)
