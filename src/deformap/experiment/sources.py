"""The registry of benchmark data sources: where ``deformap bench --build --data NAME`` gets its
sessions. Every source is registered here, once, with a one-line description and the name of its
folder inside the data folder; the command line's ``--data`` choices and help read this registry.

A source either loads sessions (ground-truth trajectories, optionally with descriptors), from
which :func:`deformap.experiment.build.build_benchmark` cuts, pairs and writes the task maps, or
(``nordland``) writes its own task maps and returns their records.

Where the data lives, for a source that needs a folder (in this order):

1. ``--data-dir DIR`` (``data_dir=``): the source's own folder, e.g. ``.../kitti_odometry_poses``;
2. the environment variable ``DEFORMAP_DATA_DIR``: a folder holding one folder per source, named
   as registered (``DEFORMAP_DATA_DIR/kitti_odometry_poses`` and so on);
3. in a source checkout only: ``../shared/data`` beside the repository, when it exists.

With none of these, the build stops with an error naming ``--data-dir`` and ``DEFORMAP_DATA_DIR``.

>>> data_source_names()
('synthetic', 'nclt-gps', 'kitti', 'nordland', 'nclt', 'sessions')
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deformap.config import Config
from deformap.errors import InputError
from deformap.experiment.sessions import Session, gps_sessions, kitti_sessions, nclt_sessions, synthetic_sessions

DATA_DIR_ENV = "DEFORMAP_DATA_DIR"
"""Environment variable naming the data folder (one folder per data source inside)."""


@dataclass(frozen=True)
class SourceRequest:
    """What a source is asked for.

    Attributes:
        out: the benchmark folder being built (a source writing its own maps writes them here).
        config: the matching parameters (odometry noise of the task maps).
        pairs: task pairs kept per ordered session pair.
        gps_windows: time windows the NCLT GPS log is split into.
        seed: seeds the world, the appearance and the odometry noise.
        folder: the source's data folder (None for a source that needs none).
        descriptor_dir: a folder of real descriptor files (only for a source that accepts one).
    """

    out: Path
    config: Config
    pairs: int
    gps_windows: int
    seed: int
    folder: Path | None
    descriptor_dir: Path | None = None


@dataclass(frozen=True)
class LoadedSessions:
    """A session source's output: the sessions, whether tasks pair passes of one session (one
    drive revisiting its streets) rather than two sessions, and facts for the manifest's ``source``."""

    sessions: list[Session]
    same_session: bool = False
    facts: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class WrittenTasks:
    """A source that writes its own task maps: their manifest records and manifest summary entries."""

    records: list[dict[str, Any]]
    summary: dict[str, Any] = field(default_factory=dict)


SourceLoader = Callable[[SourceRequest], "LoadedSessions | WrittenTasks"]


@dataclass(frozen=True)
class DataSource:
    """One registered data source.

    Attributes:
        name: what ``--data`` takes, and the manifest's ``data``.
        description: one line for the command line's help.
        load: the loader (sessions to cut into tasks, or tasks it wrote itself).
        folder: its folder's name inside the data folder; None when it needs no data.
        accepts_descriptors: whether ``--descriptors DIR`` (real descriptor files) applies to it.
    """

    name: str
    description: str
    load: SourceLoader
    folder: str | None = None
    accepts_descriptors: bool = False


_REGISTRY: dict[str, DataSource] = {}


def register_data_source(name: str, description: str, folder: str | None = None,
                         accepts_descriptors: bool = False) -> Callable[[SourceLoader], SourceLoader]:
    """Decorator registering a data source's loader under ``name``; returns the loader unchanged."""
    if name in _REGISTRY:
        raise ValueError(f"data source {name!r} is already registered")

    def decorate(load: SourceLoader) -> SourceLoader:
        _REGISTRY[name] = DataSource(name, description, load, folder, accepts_descriptors)
        return load

    return decorate


def unregister_data_source(name: str) -> None:
    """Remove a registered data source (for tests that register one for a while)."""
    _REGISTRY.pop(name, None)


def data_source_names() -> tuple[str, ...]:
    """The registered data sources' names, in registration order."""
    return tuple(_REGISTRY)


def get_data_source(name: str) -> DataSource:
    """The data source registered as ``name``; an unknown name is bad input listing the registered ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InputError(f"unknown --data {name!r}; choose one of {', '.join(_REGISTRY)}") from None


def checkout_data_dir() -> Path | None:
    """``../shared/data`` beside the repository when this package runs from a source checkout
    (``<repo>/src/deformap/...`` with ``<repo>/pyproject.toml``) and that folder exists, else None."""
    here = Path(__file__).resolve()
    repo = here.parents[3]
    if here.parents[2].name != "src" or not (repo / "pyproject.toml").is_file():
        return None  # an installed package: no repository around it
    shared = repo.parent / "shared" / "data"
    return shared if shared.is_dir() else None


def data_root() -> Path | None:
    """The folder holding one folder per data source: ``$DEFORMAP_DATA_DIR``, else the checkout's
    ``../shared/data`` (:func:`checkout_data_dir`), else None."""
    env = os.environ.get(DATA_DIR_ENV)
    return Path(env) if env else checkout_data_dir()


def source_folder(source: DataSource, data_dir: str | Path | None = None) -> Path | None:
    """The data folder of ``source`` (see the module docstring for the order); None when it needs none."""
    if data_dir is not None:
        return Path(data_dir)
    if source.folder is None:
        return None
    root = data_root()
    if root is not None:
        return root / source.folder
    raise InputError(f"--data {source.name}: no data folder; give --data-dir DIR (the {source.folder} folder) or "
                     f"set {DATA_DIR_ENV} to the folder that holds {source.folder}/")


@register_data_source("synthetic", "the built-in synthetic campus (four sessions and their simulated appearance)")
def _synthetic(request: SourceRequest) -> LoadedSessions:
    return LoadedSessions(synthetic_sessions(request.seed))


@register_data_source("nclt-gps", "the NCLT 2012-01-08 consumer GPS log, cleaned and split into time windows",
                      folder="nclt_gps_2012-01-08")
def _nclt_gps(request: SourceRequest) -> LoadedSessions:
    assert request.folder is not None
    sessions, report = gps_sessions(request.folder, request.gps_windows)
    return LoadedSessions(sessions, facts={"gps": report})


@register_data_source("kitti", "KITTI odometry ground truth, sequences 00, 02, 05, 06, 09 (passes of one drive)",
                      folder="kitti_odometry_poses")
def _kitti(request: SourceRequest) -> LoadedSessions:
    assert request.folder is not None
    return LoadedSessions(kitti_sessions(request.folder), same_session=True)


@register_data_source("nordland", "Nordland summer/winter images (64x32), patch-normalised descriptors",
                      folder="nordland_64x32_summer_winter")
def _nordland(request: SourceRequest) -> WrittenTasks:
    from deformap.experiment.nordland import build_nordland

    assert request.folder is not None
    return WrittenTasks(build_nordland(request.out, request.config, request.seed, request.pairs, request.folder))


@register_data_source("nclt", "NCLT ground truth; real descriptors with --descriptors, else simulated",
                      folder="nclt", accepts_descriptors=True)
def _nclt(request: SourceRequest) -> LoadedSessions:
    assert request.folder is not None
    return LoadedSessions(nclt_sessions(request.folder, descriptor_dir=request.descriptor_dir))


@register_data_source("sessions", "whole sessions: every ordered pair of a synthetic world with extra sessions "
                      "(--sessions N), plus KITTI passes and Nordland traverses where their data is found")
def _sessions(request: SourceRequest) -> LoadedSessions:
    raise InputError("--data sessions builds a whole-session benchmark, not tasks: "
                     "deformap.experiment.whole_sessions.build_sessions_benchmark (`deformap bench --build DIR "
                     "--data sessions`)")
