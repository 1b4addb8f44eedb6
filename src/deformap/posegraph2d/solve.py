"""One call that solves a 2-D pose graph with a registered method and says what it decided
(the Python API behind ``deformap solve``)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from deformap.posegraph2d.graph import PoseGraph2D
from deformap.posegraph2d.methods import DEFAULT_METHOD, Selection, get_method
from deformap.posegraph2d.params import SolveParams


@dataclass(frozen=True, eq=False)
class Solved:
    """A solved graph: the method's :class:`Selection`, its name and its time.

    Attributes:
        seconds: wall time of the method (reading and writing excluded).
        cpu_seconds: process CPU time of the method (all threads), a steadier measure on a
            loaded machine.
    """

    graph: PoseGraph2D
    method: str
    selection: Selection
    params: SolveParams
    seconds: float
    cpu_seconds: float

    def payload(self) -> dict[str, Any]:
        """The ``deformap solve`` JSON (SPEC section 11): poses by vertex id, one record per candidate
        loop in input order, the method, times, the parameters and the seed (null: no method draws
        random numbers)."""
        loops = self.graph.loops
        first = int(self.graph.ids[0])
        records = [{"from": int(a) + first, "to": int(b) + first, "inlier": bool(k), "weight": float(w)}
                   for a, b, k, w in zip(loops.i.tolist(), loops.j.tolist(), self.selection.inlier.tolist(),
                                         self.selection.weight.tolist())]
        return {
            "graph": self.graph.path,
            "method": self.method,
            "poses": np.asarray(self.selection.poses).tolist(),
            "vertex_ids": self.graph.ids.tolist(),
            "loops": records,
            "inliers": int(self.selection.inlier.sum()),
            "candidate_loops": len(loops),
            "odometry_edges": len(self.graph.odometry),
            "details": self.selection.details,
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "config": {"solve": self.params.to_dict()},
            "seed": None,
        }


def solve_graph(graph: PoseGraph2D, method: str = DEFAULT_METHOD, params: SolveParams | None = None) -> Solved:
    """Solve ``graph`` with the registered ``method`` (``deformap.posegraph2d.methods``)."""
    params = params or SolveParams()
    spec = get_method(method)
    wall, cpu = time.perf_counter(), time.process_time()
    selection = spec.function(graph, params)
    return Solved(graph, method, selection, params, time.perf_counter() - wall, time.process_time() - cpu)
