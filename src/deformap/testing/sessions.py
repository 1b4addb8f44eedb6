"""A small synthetic campus with a few short sessions, for merge tests (a second to build).

The built-in world's machinery (roads, routes, odometry, appearance) on a 500 m campus with a
3 x 3 grid, sessions of a few hundred poses and short descriptors (64-d: shorter than the paper's
128 PCA dimensions, so front-ends with a PCA, as the paper's, do not apply).
"""

from __future__ import annotations

from pathlib import Path

from deformap.config import Config
from deformap.synthetic.appearance import AppearanceParams
from deformap.synthetic.roads import RoadParams
from deformap.synthetic.routes import RouteParams
from deformap.synthetic.world import World, WorldConfig, build_world, write_world


def small_world_config(sessions: int = 3, poses: int = 900, descriptor_dim: int = 64) -> WorldConfig:
    """A 500 m campus whose ``sessions`` routes of ``poses`` poses share at least 150 m each."""
    names = tuple(f"t{k}" for k in range(sessions))
    return WorldConfig(
        roads=RoadParams(extent_m=500.0, grid_size=3, jitter_m=10.0, diagonals=1),
        routes=RouteParams(names=names, poses=(poses,) * sessions, min_self_revisit_m=0.0, min_shared_m=150.0),
        appearance=AppearanceParams(descriptor_dim=descriptor_dim),
    )


def small_world(sessions: int = 3, seed: int = 0, poses: int = 900) -> World:
    """The small world of :func:`small_world_config`."""
    return build_world(small_world_config(sessions, poses), seed)


def write_small_world(folder: str | Path, sessions: int = 3, seed: int = 0, poses: int = 900) -> list[Path]:
    """Write the small world's maps into ``folder``; returns the map files in session order."""
    world = small_world(sessions, seed, poses)
    write_world(world, Path(folder))
    return [Path(folder) / f"{name}.npz" for name in world.sessions]


def merge_test_config() -> Config:
    """The merge's defaults (the matcher's: robust on the sequence front-end, which needs no PCA,
    so the 64-d descriptors serve as they are)."""
    from deformap.multisession.run import default_config

    return default_config()
