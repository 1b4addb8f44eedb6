"""The road network of the synthetic campus: a seeded graph of polyline roads in the world frame.

The campus is a jittered grid of intersections (like a planned university campus) with a few
diagonal roads; some grid streets are left out, and some roads are curved (one bend or an S),
so routes see straight stretches, curves and intersections of several degrees. Every
intersection keeps at least two roads, so a vehicle can always drive on without a U-turn.

Coordinates are metres in the world frame, x east and y north, the campus spanning about
``[0, extent_m]²``. This module is pure computation (no I/O) and sits at the bottom of
``deformap.synthetic``: routes are built on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np
from numpy.typing import NDArray

from deformap.errors import ConfigError


@dataclass(frozen=True)
class RoadParams:
    """Parameters of the road network (metres unless stated)."""

    extent_m: float = 1000.0
    """Side of the square campus; intersections span ``[0, extent_m]`` in x and y."""
    grid_size: int = 5
    """Intersections per side of the grid (5 gives 250 m blocks on a 1 km campus)."""
    jitter_m: float = 25.0
    """Standard deviation of the random shift of each intersection from its grid position."""
    removed_fraction: float = 0.15
    """Fraction of grid streets left out (never one that would leave an intersection with fewer
    than two roads or split the network)."""
    diagonals: int = 2
    """Diagonal roads across grid blocks (at most one per block)."""
    curved_fraction: float = 0.4
    """Fraction of roads that are curved rather than straight."""
    curve_bulge: float = 0.12
    """Largest sideways bulge of a curved road, as a fraction of its chord length."""
    point_spacing_m: float = 1.0
    """Spacing of the points of each road polyline."""

    def __post_init__(self) -> None:
        _positive(self, ("extent_m", "point_spacing_m"))
        if not isinstance(self.grid_size, int) or self.grid_size < 3:
            raise ConfigError(f"road field 'grid_size': must be an integer >= 3, got {self.grid_size!r}")
        if not isinstance(self.diagonals, int) or self.diagonals < 0:
            raise ConfigError(f"road field 'diagonals': must be a non-negative integer, got {self.diagonals!r}")
        for name in ("removed_fraction", "curved_fraction"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ConfigError(f"road field '{name}': must be in [0, 1], got {value!r}")
        for name in ("jitter_m", "curve_bulge"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0.0):
                raise ConfigError(f"road field '{name}': must be non-negative, got {value!r}")


def _positive(obj: object, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and value > 0):
            raise ConfigError(f"{type(obj).__name__} field '{name}': must be a positive number, got {value!r}")


@dataclass(frozen=True, eq=False)
class Road:
    """One road between two intersections.

    Attributes:
        start, end: indices of the intersections it joins.
        points: (M, 2) polyline from ``start`` to ``end`` (world frame, metres), first and last
            points exactly at the two intersections.
    """

    start: int
    end: int
    points: NDArray[np.float64]

    @property
    def length_m(self) -> float:
        """Length of the polyline in metres."""
        return float(np.linalg.norm(np.diff(self.points, axis=0), axis=1).sum())


@dataclass(frozen=True, eq=False)
class RoadNetwork:
    """A graph of roads: intersections (nodes) joined by polyline roads (edges).

    Attributes:
        nodes: (V, 2) intersection positions (world frame, metres).
        roads: the roads; road ``e`` joins ``roads[e].start`` and ``roads[e].end``.
    """

    nodes: NDArray[np.float64]
    roads: tuple[Road, ...]

    def incident(self, node: int) -> list[int]:
        """Indices of the roads meeting at intersection ``node``."""
        return [e for e, r in enumerate(self.roads) if node in (r.start, r.end)]

    def degrees(self) -> NDArray[np.int64]:
        """(V,) number of roads meeting at each intersection."""
        deg = np.zeros(len(self.nodes), dtype=np.int64)
        for r in self.roads:
            deg[r.start] += 1
            deg[r.end] += 1
        return deg

    def total_length_m(self) -> float:
        """Sum of all road lengths in metres."""
        return float(sum(r.length_m for r in self.roads))

    def polyline(self, road: int, forward: bool = True) -> NDArray[np.float64]:
        """(M, 2) points of a road in the driving direction (``forward``: start to end)."""
        pts = self.roads[road].points
        return pts if forward else pts[::-1]


def _connected(n_nodes: int, edges: list[tuple[int, int]]) -> bool:
    parent = list(range(n_nodes))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for u, v in edges:
        parent[find(u)] = find(v)
    return len({find(i) for i in range(n_nodes)}) == 1


def _road_shape(a: NDArray[np.float64], b: NDArray[np.float64], kind: str, bulge: float, spacing: float
                ) -> NDArray[np.float64]:
    """Polyline from ``a`` to ``b``: straight, one bend (quadratic Bézier) or an S (cubic Bézier).

    ``bulge`` is the signed sideways offset of the control points as a fraction of the chord.
    """
    chord = b - a
    length = float(np.linalg.norm(chord))
    normal = np.array([-chord[1], chord[0]]) / length
    if kind == "straight":
        ctrl = [a, b]
    elif kind == "bend":
        ctrl = [a, a + 0.5 * chord + 2.0 * bulge * length * normal, b]
    else:  # "s": control points pushed to opposite sides
        ctrl = [a, a + chord / 3 + 1.5 * bulge * length * normal, a + 2 * chord / 3 - 1.5 * bulge * length * normal, b]
    # Evaluate densely, then resample to even arc-length spacing so routes get ~uniform points.
    t = np.linspace(0.0, 1.0, max(int(length * 4), 8))[:, None]
    deg = len(ctrl) - 1
    curve = sum(comb(deg, i) * t**i * (1 - t) ** (deg - i) * ctrl[i] for i in range(deg + 1))
    return resample_polyline(np.asarray(curve), spacing)


def resample_polyline(points: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Resample a (M, 2) polyline at even arc-length steps close to ``spacing`` metres, keeping both ends."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(int(round(s[-1] / spacing)), 1)
    targets = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(targets, s, points[:, 0]), np.interp(targets, s, points[:, 1])])


def build_roads(params: RoadParams, rng: np.random.Generator) -> RoadNetwork:
    """A seeded campus road network (see the module docstring for its shape)."""
    n = params.grid_size
    step = params.extent_m / (n - 1)
    gx, gy = np.meshgrid(np.arange(n) * step, np.arange(n) * step, indexing="ij")
    nodes = np.column_stack([gx.ravel(), gy.ravel()]) + rng.normal(0.0, params.jitter_m, (n * n, 2))

    def node(i: int, j: int) -> int:
        return i * n + j

    grid = [(node(i, j), node(i + 1, j)) for i in range(n - 1) for j in range(n)]
    grid += [(node(i, j), node(i, j + 1)) for i in range(n) for j in range(n - 1)]
    cells = rng.permutation((n - 1) * (n - 1))[: min(params.diagonals, (n - 1) * (n - 1))]
    diagonals = []
    for c in cells:
        i, j = divmod(int(c), n - 1)
        if rng.random() < 0.5:
            diagonals.append((node(i, j), node(i + 1, j + 1)))
        else:
            diagonals.append((node(i + 1, j), node(i, j + 1)))
    edges = grid + diagonals

    # Leave out grid streets in random order while every intersection keeps two roads and the
    # network stays connected, so any route can go on without turning back.
    to_remove = int(round(params.removed_fraction * len(grid)))
    deg = np.zeros(n * n, dtype=np.int64)
    for u, v in edges:
        deg[u] += 1
        deg[v] += 1
    for k in rng.permutation(len(grid)):
        if to_remove == 0:
            break
        u, v = grid[k]
        if deg[u] <= 2 or deg[v] <= 2:
            continue
        trial = [e for e in edges if e != (u, v)]
        if not _connected(n * n, trial):
            continue
        edges = trial
        deg[u] -= 1
        deg[v] -= 1
        to_remove -= 1

    roads = []
    for u, v in edges:
        if rng.random() < params.curved_fraction:
            kind = "bend" if rng.random() < 0.6 else "s"
            bulge = params.curve_bulge * rng.uniform(0.5, 1.0) * rng.choice([-1.0, 1.0])
        else:
            kind, bulge = "straight", 0.0
        pts = _road_shape(nodes[u], nodes[v], kind, bulge, params.point_spacing_m)
        pts[0], pts[-1] = nodes[u], nodes[v]
        pts.setflags(write=False)
        roads.append(Road(start=u, end=v, points=pts))
    nodes.setflags(write=False)
    return RoadNetwork(nodes=nodes, roads=tuple(roads))
