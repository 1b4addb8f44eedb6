"""The four sessions' routes through the synthetic campus: ground-truth poses at 1 m spacing.

Each session starts at the same intersection (the campus gate, as the NCLT sessions all start
near the same spot) and drives a random walk over the road network without U-turns. Streets
have a seeded popularity (main roads versus side streets) that steers every session, so the
sessions share many streets, some in the same direction and some in the opposite one; a street
already driven by the same session is less likely to be taken again but not excluded, so each
route also revisits some of its own streets, as real campus drives do (a benchmark later cuts
loop-less pieces out of them). A route is drawn again (from the same generator) until it
revisits at least ``min_self_revisit_m`` of its own streets and shares at least
``min_shared_m`` with the earlier sessions; the four routes are drawn again until some pair of
sessions shares a street in the same direction and some pair in the opposite direction.

The path is traced on the right-hand lane (``lane_offset_m`` right of the road's centre line),
its corners at intersections rounded by parabolic arcs tangent to both roads, and resampled at exactly
``spacing_m`` metres; the heading of every pose is the direction of the path's tangent, so it
turns smoothly through curves and at intersections. Poses are ``(x, y, theta)`` in the world
frame (metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.errors import ConfigError
from deformap.geometry.se2 import wrap_angle
from deformap.synthetic.roads import RoadNetwork, resample_polyline

SESSIONS = ("01", "03", "08", "11")
"""Session names of the paper's NCLT benchmark, one per season (index 0..3)."""


@dataclass(frozen=True)
class RouteParams:
    """Parameters of the sessions' routes (metres unless stated)."""

    names: tuple[str, ...] = SESSIONS
    """Session names; session ``k`` is driven in season ``k``."""
    poses: tuple[int, ...] = (2618, 2632, 2410, 2450)
    """Poses per session (the paper's NCLT counts); a route is ``(poses - 1) * spacing_m`` long."""
    spacing_m: float = 1.0
    """Distance travelled between consecutive poses."""
    lane_offset_m: float = 2.0
    """The vehicle drives this far right of the road's centre line (opposite lanes are twice apart)."""
    corner_radius_m: float = 12.0
    """Size of the rounded corner at an intersection: the path leaves each road
    ``corner_radius_m * tan(turn / 2)`` before the intersection (12 m for a right angle) and
    joins the next one as far after it, along a parabolic arc."""
    popularity_sigma: float = 1.0
    """Spread (log-normal sigma) of the streets' popularity; larger concentrates traffic on main roads."""
    max_turn_rad: float = 1.9
    """Sharpest turn taken at an intersection (radians; 1.9 is about 109 degrees) unless no other road leads on."""
    revisit_penalty: float = 0.3
    """Factor on a street's weight for each time this session has already driven it."""
    min_self_revisit_m: float = 150.0
    """Each route drives at least this much of its own streets a second time."""
    min_shared_m: float = 300.0
    """Each route after the first shares at least this much street with the earlier sessions."""
    max_tries: int = 500
    """Draws allowed before giving up on the constraints above (a :class:`ConfigError`)."""

    def __post_init__(self) -> None:
        if len(self.names) != len(self.poses) or not self.names:
            raise ConfigError(
                f"route fields 'names' and 'poses': need one pose count per session, got {self.names!r} and {self.poses!r}"
            )
        if len(set(self.names)) != len(self.names):
            raise ConfigError(f"route field 'names': session names must be distinct, got {self.names!r}")
        for p in self.poses:
            if not isinstance(p, (int, np.integer)) or p < 2:
                raise ConfigError(f"route field 'poses': each session needs at least 2 poses, got {p!r}")
        for name in ("spacing_m", "corner_radius_m", "revisit_penalty", "max_turn_rad"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"route field '{name}': must be a positive number, got {value!r}")
        for name in ("lane_offset_m", "popularity_sigma", "min_self_revisit_m", "min_shared_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0):
                raise ConfigError(f"route field '{name}': must be non-negative, got {value!r}")
        if not isinstance(self.max_tries, int) or self.max_tries < 1:
            raise ConfigError(f"route field 'max_tries': must be a positive integer, got {self.max_tries!r}")


Street = tuple[int, bool]
"""One street driven: (road index, forward = from the road's start to its end)."""


@dataclass(frozen=True, eq=False)
class Route:
    """A session's drive.

    Attributes:
        name: the session name ("01", ...).
        season: season index (0..3).
        streets: the roads driven, in order, with their driving direction.
        poses: (N, 3) ground-truth poses (world frame; metres, radians), ``spacing_m`` apart.
    """

    name: str
    season: int
    streets: tuple[Street, ...]
    poses: NDArray[np.float64]

    def length_m(self) -> float:
        """Distance driven in metres."""
        return float(np.linalg.norm(np.diff(self.poses[:, :2], axis=0), axis=1).sum())


def _direction(network: RoadNetwork, road: int, forward: bool, at_end: bool) -> float:
    """Driving direction (rad) on a road where it leaves its first node or reaches its last."""
    pts = network.polyline(road, forward)
    d = pts[-1] - pts[-3] if at_end else pts[2] - pts[0]
    return float(np.arctan2(d[1], d[0]))


def _walk(network: RoadNetwork, home: int, length_m: float, popularity: NDArray[np.float64],
          params: RouteParams, rng: np.random.Generator) -> list[Street]:
    """A random walk of at least ``length_m`` metres from ``home`` with no U-turns or hairpins."""
    incident = [network.incident(v) for v in range(len(network.nodes))]
    lengths = np.array([r.length_m for r in network.roads])
    driven = np.zeros(len(network.roads))
    streets: list[Street] = []
    node, came_by, total = home, -1, 0.0
    heading = None
    while total < length_m:
        options = [e for e in incident[node] if e != came_by] or incident[node]
        if heading is not None:
            # Hairpin turns would fold the smoothed path onto itself; take them only if forced.
            turns = [abs(float(wrap_angle(_direction(network, e, network.roads[e].start == node, False) - heading)))
                     for e in options]
            gentle = [e for e, t in zip(options, turns) if t <= params.max_turn_rad]
            options = gentle or [options[int(np.argmin(turns))]]
        w = popularity[options] * params.revisit_penalty ** driven[options]
        e = options[int(rng.choice(len(options), p=w / w.sum()))]
        road = network.roads[e]
        forward = road.start == node
        streets.append((e, forward))
        driven[e] += 1
        total += lengths[e]
        node, came_by = (road.end if forward else road.start), e
        heading = _direction(network, e, forward, True)
    return streets


def _driven_streets(network: RoadNetwork, streets: list[Street], length_m: float) -> list[Street]:
    """The streets fully or partly driven within the first ``length_m`` metres."""
    out, total = [], 0.0
    for e, fwd in streets:
        if total >= length_m:
            break
        out.append((e, fwd))
        total += network.roads[e].length_m
    return out


def _self_revisit_m(network: RoadNetwork, streets: list[Street]) -> float:
    seen: set[int] = set()
    again = 0.0
    for e, _ in streets:
        if e in seen:
            again += network.roads[e].length_m
        seen.add(e)
    return again


def shared_streets(a: tuple[Street, ...] | list[Street], b: tuple[Street, ...] | list[Street]
                   ) -> tuple[set[int], set[int]]:
    """Roads driven by both street lists: (in the same direction at least once, in opposite directions at least once)."""
    dirs_a: dict[int, set[bool]] = {}
    for e, f in a:
        dirs_a.setdefault(e, set()).add(f)
    same, opposite = set(), set()
    for e, f in b:
        if e in dirs_a:
            if f in dirs_a[e]:
                same.add(e)
            if (not f) in dirs_a[e]:
                opposite.add(e)
    return same, opposite


def _rounded_centre_line(network: RoadNetwork, streets: list[Street], radius: float) -> NDArray[np.float64]:
    """The centre line along the streets with each intersection replaced by a parabolic arc.

    The arc is the quadratic Bézier from the point ``t`` before the intersection to the point
    ``t`` after it, with the intersection as control point; roads end straight, so the arc is
    tangent to both and the heading stays continuous.
    """
    fine = 0.25
    parts = [resample_polyline(network.polyline(e, f), fine) for e, f in streets]
    cut = [0] * (len(parts) + 1)  # points trimmed at the junction before part k
    arcs = []
    for k in range(len(parts) - 1):
        a, b = parts[k], parts[k + 1]
        d_in, d_out = a[-1] - a[-9], b[8] - b[0]
        turn = abs(float(wrap_angle(np.arctan2(d_out[1], d_out[0]) - np.arctan2(d_in[1], d_in[0]))))
        t = min(radius * np.tan(turn / 2.0), 0.4 * len(a) * fine, 0.4 * len(b) * fine)
        n = int(round(t / fine))
        cut[k + 1] = n
        if n == 0:
            arcs.append(np.zeros((0, 2)))
            continue
        p0, p1, p2 = a[-1 - n], a[-1], b[n]
        u = np.linspace(0.0, 1.0, max(int(4 * t / fine), 4))[1:-1, None]
        arcs.append((1 - u) ** 2 * p0 + 2 * u * (1 - u) * p1 + u**2 * p2)
    pieces = []
    for k, part in enumerate(parts):
        start = cut[k] if k > 0 else 0
        stop = len(part) - cut[k + 1] if k < len(parts) - 1 else len(part)
        pieces.append(part[start:stop] if k == 0 else part[start + (cut[k] == 0):stop])
        if k < len(arcs):
            pieces.append(arcs[k])
    return np.concatenate(pieces)


def trace(network: RoadNetwork, streets: list[Street], n_poses: int, params: RouteParams) -> NDArray[np.float64]:
    """(n_poses, 3) poses along the streets: right-hand lane, rounded corners, ``spacing_m`` apart.

    Raises:
        ConfigError: the streets are shorter than the poses asked for.
    """
    centre = resample_polyline(_rounded_centre_line(network, streets, params.corner_radius_m), 0.5)
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    right = np.column_stack([tangent[:, 1], -tangent[:, 0]])
    path = resample_polyline(centre + params.lane_offset_m * right, params.spacing_m)
    if len(path) < n_poses:
        raise ConfigError(f"route of {len(path)} poses is shorter than the {n_poses} asked for")
    path = path[:n_poses]
    # Heading from the central-difference tangent of the evenly spaced path: smooth through turns.
    d = np.gradient(path, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    return np.column_stack([path, heading])


def build_routes(network: RoadNetwork, params: RouteParams, rng: np.random.Generator) -> tuple[Route, ...]:
    """The sessions' routes over ``network`` (see the module docstring for how they are drawn).

    Raises:
        ConfigError: the constraints cannot be met within ``max_tries`` draws (e.g. a network too
            small for the route lengths).
    """
    home = int(rng.integers(len(network.nodes)))
    popularity = rng.lognormal(0.0, params.popularity_sigma, len(network.roads))
    for _ in range(params.max_tries):
        plans: list[list[Street]] = []
        for k, n in enumerate(params.poses):
            length = (n - 1) * params.spacing_m
            margin = 50.0 + 0.05 * length  # the metres that rounding the corners cuts off
            for _try in range(params.max_tries):
                walk = _walk(network, home, length + margin, popularity, params, rng)
                driven = _driven_streets(network, walk, length)
                if _self_revisit_m(network, driven) < params.min_self_revisit_m:
                    continue
                if k > 0:
                    earlier = [s for p in plans for s in p]
                    same, opp = shared_streets(earlier, driven)
                    if sum(network.roads[e].length_m for e in same | opp) < params.min_shared_m:
                        continue
                plans.append(walk)
                break
            else:
                raise ConfigError(
                    f"could not draw route {params.names[k]} meeting the revisit/overlap constraints "
                    f"in {params.max_tries} tries"
                )
        driven_all = [_driven_streets(network, w, (n - 1) * params.spacing_m) for w, n in zip(plans, params.poses)]
        any_same = any_opp = len(plans) == 1
        for i in range(len(plans)):
            for j in range(i + 1, len(plans)):
                same, opp = shared_streets(driven_all[i], driven_all[j])
                any_same |= bool(same)
                any_opp |= bool(opp)
        if any_same and any_opp:
            break
    else:
        raise ConfigError(f"could not draw routes sharing streets in both directions in {params.max_tries} tries")
    routes = []
    for k, (name, n, walk) in enumerate(zip(params.names, params.poses, plans)):
        poses = trace(network, walk, n, params)
        poses.setflags(write=False)
        driven = _driven_streets(network, walk, (n - 1) * params.spacing_m)
        routes.append(Route(name=name, season=k, streets=tuple(driven), poses=poses))
    return tuple(routes)


@dataclass(frozen=True)
class ExtraRouteParams:
    """Sessions beyond the four built-in ones (``deformap world --sessions N`` with N > 4).

    Another fleet on the same campus: each extra session starts at its own random intersection
    (not the gate), drives a shorter route drawn from its own street popularity (its own habits),
    and needs neither a self-revisit nor an overlap with the other sessions, so a world of many
    sessions holds pairs that share streets and pairs that share none. Extra session ``k``
    (``k = 4, 5, ...``) is named ``s<k>`` (``"s04"``...) and driven in season ``k``; the lane,
    corners, spacing and turn rules are the built-in sessions' (:class:`RouteParams`).
    """

    count: int = 0
    """Number of extra sessions."""
    min_poses: int = 600
    """Fewest poses of an extra session (``spacing_m`` apart)."""
    max_poses: int = 1400
    """Most poses of an extra session; each draws its count uniformly in ``[min_poses, max_poses]``."""

    def __post_init__(self) -> None:
        if not isinstance(self.count, (int, np.integer)) or isinstance(self.count, bool) or self.count < 0:
            raise ConfigError(f"extra route field 'count': must be a non-negative integer, got {self.count!r}")
        for name in ("min_poses", "max_poses"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 2:
                raise ConfigError(f"extra route field '{name}': must be an integer >= 2, got {value!r}")
        if self.max_poses < self.min_poses:
            raise ConfigError(
                f"extra route fields 'min_poses' and 'max_poses': need min <= max, got {self.min_poses} and {self.max_poses}"
            )

    def names(self, first: int) -> tuple[str, ...]:
        """The extra sessions' names when the built-in ones are ``first`` sessions."""
        return tuple(f"s{k:02d}" for k in range(first, first + self.count))


def build_extra_routes(network: RoadNetwork, params: RouteParams, extra: ExtraRouteParams,
                       rng: np.random.Generator) -> tuple[Route, ...]:
    """The extra sessions' routes (see :class:`ExtraRouteParams`), seasons after the built-in ones.

    Drawn from ``rng`` alone (a generator of their own), so adding extra sessions never changes
    the built-in ones.
    """
    first = len(params.names)
    routes = []
    for k, name in enumerate(extra.names(first), start=first):
        n = int(rng.integers(extra.min_poses, extra.max_poses + 1))
        home = int(rng.integers(len(network.nodes)))
        popularity = rng.lognormal(0.0, params.popularity_sigma, len(network.roads))
        length = (n - 1) * params.spacing_m
        walk = _walk(network, home, length + 50.0 + 0.05 * length, popularity, params, rng)
        poses = trace(network, walk, n, params)
        poses.setflags(write=False)
        routes.append(Route(name=name, season=k, streets=tuple(_driven_streets(network, walk, length)), poses=poses))
    return tuple(routes)
