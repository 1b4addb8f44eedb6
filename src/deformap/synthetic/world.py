"""The built-in synthetic campus: roads, four seasonal sessions (or more) and their maps, from one seed.

``build_world(config, seed)`` draws the road network, the four sessions' routes ("01", "03",
"08", "11", seasons 0..3), noisy odometry (the noise model of docs/design.md, "Benchmark"), and
simulated descriptors; each session becomes a :class:`deformap.maps.Map` whose ``poses`` are the dead reckoning of its
odometry from the origin (the session's own map frame) and whose ``ground_truth`` is the true
route in the world frame. ``write_world`` stores one map file per session and ``world.json``
(docs/world.md).

All randomness comes from ``seed``: child generators are spawned from one
:class:`numpy.random.SeedSequence` (roads and routes, the appearance model, then per session
odometry and image noise), so the same seed and config give identical arrays. Extra sessions
(``WorldConfig.extra_routes``, ``deformap world --sessions N``) draw from one further child of
the same seed sequence, spawned after all of those, so a world with more sessions holds the
four built-in sessions unchanged, bit for bit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deformap.errors import ConfigError
from deformap.maps import Map
from deformap.odometry import OdometryNoise, simulate_odometry
from deformap.synthetic.appearance import AppearanceModel, AppearanceParams
from deformap.synthetic.roads import RoadNetwork, RoadParams, build_roads
from deformap.synthetic.routes import ExtraRouteParams, Route, RouteParams, build_extra_routes, build_routes


@dataclass(frozen=True)
class WorldConfig:
    """Every parameter of the synthetic world, with the defaults of the built-in campus."""

    roads: RoadParams = field(default_factory=RoadParams)
    """The road network: extent (1 km square), grid, curves, removed streets."""
    routes: RouteParams = field(default_factory=RouteParams)
    """The sessions: names, pose counts (the paper's 2,618 / 2,632 / 2,410 / 2,450), 1 m spacing."""
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    """Odometry noise: 1% of translation, 0.01 rad/m plus 1% of the turned angle (docs/design.md, "Benchmark")."""
    appearance: AppearanceParams = field(default_factory=AppearanceParams)
    """The appearance simulation (descriptor_dim 4,096 by default)."""
    speed_mps: float = 5.0
    """Driving speed (m/s) that sets the timestamps: one pose per spacing_m / speed_mps seconds."""
    extra_routes: ExtraRouteParams = field(default_factory=ExtraRouteParams)
    """Sessions beyond the built-in ones (none by default; ``deformap world --sessions N``)."""

    def __post_init__(self) -> None:
        for name, kind in (("roads", RoadParams), ("routes", RouteParams), ("odometry", OdometryNoise),
                           ("appearance", AppearanceParams), ("extra_routes", ExtraRouteParams)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"world field '{name}': expected {kind.__name__}, got {type(getattr(self, name)).__name__}")
        if not (isinstance(self.speed_mps, (int, float)) and self.speed_mps > 0):
            raise ConfigError(f"world field 'speed_mps': must be a positive number, got {self.speed_mps!r}")

    @property
    def extent_m(self) -> float:
        """Side of the square campus in metres."""
        return self.roads.extent_m

    def to_dict(self) -> dict[str, Any]:
        """All parameters as a JSON-ready dict (tuples become lists).

        ``extra_routes`` appears only when the world has extra sessions, so the built-in world's
        ``world.json`` stays what it was before extra sessions existed.
        """

        def plain(value: Any) -> Any:
            if isinstance(value, (tuple, list)):
                return [plain(v) for v in value]
            if isinstance(value, dict):
                return {k: plain(v) for k, v in value.items()}
            if isinstance(value, np.integer):
                return int(value)
            if isinstance(value, np.floating):
                return float(value)
            return value

        out = plain(dataclasses.asdict(self))
        if self.extra_routes.count == 0:
            del out["extra_routes"]
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> WorldConfig:
        """The config from :meth:`to_dict` output; unknown keys raise :class:`ConfigError`."""
        parts = {"roads": RoadParams, "routes": RouteParams, "odometry": OdometryNoise, "appearance": AppearanceParams,
                 "extra_routes": ExtraRouteParams}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"world config: unknown field(s) {', '.join(unknown)}")
        kwargs: dict[str, Any] = {}
        for name, value in values.items():
            if name in parts:
                sub = parts[name]
                sub_known = {f.name for f in dataclasses.fields(sub)}
                bad = sorted(set(value) - sub_known)
                if bad:
                    raise ConfigError(f"world config '{name}': unknown field(s) {', '.join(bad)}")
                value = {k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
                kwargs[name] = sub(**value)
            else:
                kwargs[name] = value
        return cls(**kwargs)

    def replace(self, **changes: Any) -> WorldConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class World:
    """The built world.

    Attributes:
        config: the parameters it was built with.
        seed: the seed it was built from.
        roads: the road network (world frame, metres).
        sessions: the maps by session name ("01", "03", "08", "11", then any extra "s04", ...), in season order.
        routes: the sessions' routes (streets driven and ground-truth poses), by session name.
    """

    config: WorldConfig
    seed: int
    roads: RoadNetwork
    sessions: dict[str, Map]
    routes: dict[str, Route] = field(default_factory=dict)


def build_world(config: WorldConfig | None = None, seed: int = 0) -> World:
    """Build the synthetic campus and its sessions' maps (a few seconds with the defaults).

    Raises:
        ConfigError: invalid parameters, or routes that cannot meet their constraints.
    """
    config = WorldConfig() if config is None else config
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"world seed: must be a non-negative integer, got {seed!r}")
    root = np.random.SeedSequence(int(seed))
    geometry_seq, appearance_seq, *session_seqs = root.spawn(2 + len(config.routes.names))
    geometry_rng = np.random.default_rng(geometry_seq)
    roads = build_roads(config.roads, geometry_rng)
    routes = build_routes(roads, config.routes, geometry_rng)
    model = AppearanceModel(config.appearance, int(appearance_seq.generate_state(1, np.uint64)[0]))
    dt = config.routes.spacing_m / config.speed_mps

    sessions: dict[str, Map] = {}
    for route, seq in zip(routes, session_seqs):
        sessions[route.name] = _session_map(route, seq, model, config, dt)
    if config.extra_routes.count:
        # One further child of the root, spawned after every child above: the built-in sessions
        # never see it, so they stay identical whatever the number of extra sessions.
        (extra_seq,) = root.spawn(1)
        extra_geometry_seq, *extra_session_seqs = extra_seq.spawn(1 + config.extra_routes.count)
        extras = build_extra_routes(roads, config.routes, config.extra_routes, np.random.default_rng(extra_geometry_seq))
        routes = (*routes, *extras)
        for route, seq in zip(extras, extra_session_seqs):
            sessions[route.name] = _session_map(route, seq, model, config, dt)
    return World(config=config, seed=int(seed), roads=roads, sessions=sessions,
                 routes={r.name: r for r in routes})


def _session_map(route: Route, seq: np.random.SeedSequence, model: AppearanceModel, config: WorldConfig,
                 dt: float) -> Map:
    """One session's map: noisy odometry and descriptors along its route, from its own seed sequence."""
    odometry_seq, image_seq = seq.spawn(2)
    gt = route.poses
    odometry, cov = simulate_odometry(gt, config.odometry, np.random.default_rng(odometry_seq))
    descriptors = model.describe(gt, route.season, np.random.default_rng(image_seq))
    return Map.from_odometry(
        route.name,
        odometry,
        cov,
        descriptors,
        ground_truth=gt,
        timestamps=np.arange(len(gt)) * dt,
        metadata={"session": route.name, "season": route.season, "source": "synthetic"},
    )


def write_world(world: World, out_dir: Path) -> dict:
    """Write ``DIR/<name>.npz`` per session and ``DIR/world.json``; returns the JSON payload.

    ``world.json`` is ``{"seed", "config", "sessions": [{"name", "file", "poses", "length_m",
    "drift_m"}]}`` (docs/world.md), ``file`` relative to ``out_dir``.
    """
    from deformap.atomic import write_json
    from deformap.io.map import write_map

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for name, session in world.sessions.items():
        file = f"{name}.npz"
        write_map(out / file, session)
        entries.append({
            "name": name,
            "file": file,
            "poses": len(session),
            "length_m": round(session.length_m(), 3),
            "drift_m": round(float(session.drift_m() or 0.0), 3),
            "season": int(session.metadata["season"]),
        })
    payload = {"seed": world.seed, "config": world.config.to_dict(), "sessions": entries}
    write_json(out / "world.json", payload)
    return payload
