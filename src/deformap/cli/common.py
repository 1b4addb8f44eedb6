"""Helpers shared by the command modules: the console, map loading, config options."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.progress import Progress

from deformap.config import Config
from deformap.maps import Map

console = Console(stderr=True, highlight=False)
"""Progress and tables go to stderr so stdout stays clean for pipes."""


class ProgressDisplay(Progress):
    """rich's progress display, without the empty line rich prints after it on a non-terminal
    when it showed nothing (a transient display, or one stopped by an error before its first
    task): that line stood before ``deformap: error: ...``. A display that showed tasks still
    ends its last line."""

    def stop(self) -> None:
        if self.disable:
            return
        self.live.stop()
        if not self.console.is_interactive and not self.console.is_jupyter and self.tasks and not self.live.transient:
            self.console.print()


def load_map_arg(path: str | Path) -> Map:
    """Load a map file named on the command line (errors name the file and the field)."""
    from deformap.io.map import read_map

    return read_map(path)


def load_map_pair(query_path: str | Path, reference_path: str | Path) -> tuple[Map, Map]:
    """Load the query and reference map files; descriptors of different lengths are an
    :class:`~deformap.errors.InputError` naming both files (before any retrieval work)."""
    from deformap.errors import InputError

    from deformap.diagnostics import check_informative_descriptors

    query, reference = load_map_arg(query_path), load_map_arg(reference_path)
    check_informative_descriptors(query, f"the query {query_path}")
    check_informative_descriptors(reference, f"the reference {reference_path}")
    if query.descriptor_dim != reference.descriptor_dim:
        raise InputError(
            f"field 'descriptors': the query {query_path} has {query.descriptor_dim}-d descriptors, the reference "
            f"{reference_path} has {reference.descriptor_dim}-d (describe both maps' images the same way)")
    return query, reference


def print_warnings(lines: list[str]) -> None:
    """Print each line as a warning on the terminal (stderr)."""
    for line in lines:
        console.print(f"[yellow]warning:[/yellow] {line}")


def config_option(func: Any) -> Any:
    """Add ``--config FILE`` (a JSON object of :class:`Config` fields; unknown keys are an error)."""
    return click.option(
        "--config",
        "config_file",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        help="JSON file of parameters overriding the paper's defaults (keys as in Config, e.g. match_radius_m).",
    )(func)


def match_config(stored: Any, match_file: Path, config_file: Path | None) -> Config:
    """The config to judge or export a match with: ``--config FILE`` when given, else the one the
    match file recorded (a bad recorded config is bad input naming the match file)."""
    from deformap.errors import ConfigError, InputError

    if config_file is not None:
        return load_config(config_file)
    try:
        return Config.from_dict(stored.payload.get("config") or {})
    except (ConfigError, TypeError) as exc:
        raise InputError(f"{match_file}: field 'config': {exc}") from None


def load_config(config_file: Path | None) -> Config:
    """The config from ``--config FILE`` or the defaults."""
    from deformap.errors import ConfigError

    if config_file is None:
        return Config()
    from deformap.io.jsonfile import read_json

    values = read_json(config_file, ConfigError, "no such config file", "not valid JSON ({exc})",
                       "cannot be read as a config")
    if not isinstance(values, dict):
        raise ConfigError(f"{config_file}: expected a JSON object of parameters")
    if "config" in values and isinstance(values["config"], dict):  # accept a result file's record
        values = values["config"]
    try:
        config = Config.from_dict(values)
        # Front-end names are checked against the registry (the config layer cannot import it).
        from deformap.retrieval import get_front_end

        for name in (config.retrieval.front_end, config.robust.front_end):
            if name is not None:
                get_front_end(name)
        return config
    except (TypeError, ConfigError) as exc:  # say which file holds the bad field
        raise ConfigError(f"{config_file}: {exc}") from None


def _nearest_existing(path: Path) -> Path:
    here = path
    while not here.exists() and here != here.parent:
        here = here.parent
    return here


def _probe_folder(folder: Path, option: str, path: Path) -> None:
    """Fail unless a file can be created in ``folder`` (or in the folders that would hold it)."""
    import tempfile

    from deformap.errors import OutputError

    base = _nearest_existing(folder)
    if not base.is_dir():
        raise OutputError(f"{option} {path}: {base} is a file, not a folder")
    try:
        # A real probe: permission bits alone do not tell (root, read-only mounts, /proc).
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot write in {base} ({exc.strerror or exc})") from None


def check_output_file(path: Path | None, option: str, new_folders: bool = True) -> None:
    """Before any work: fail with an :class:`~deformap.errors.OutputError` naming ``option`` and
    ``path`` when the file could not be written, so no command stops half-way with partial output.

    A symlink is checked at its target; a character device or FIFO (``/dev/stdout``) only needs
    write permission, since it is written directly (see :mod:`deformap.atomic`). Missing folders
    on the way are created by the write unless ``new_folders`` is false: then they are an error
    (a mistyped folder would otherwise become a new tree)."""
    if path is None:
        return
    import os

    from deformap.atomic import resolve_output
    from deformap.errors import OutputError

    try:
        target, kind = resolve_output(path)
    except OutputError as exc:
        raise OutputError(f"{option} {exc}") from None
    if kind == "direct":
        if not os.access(target, os.W_OK):
            raise OutputError(f"{option} {path}: cannot be written (permission denied)")
        return
    if not new_folders and not target.parent.is_dir() and str(target.parent) != "":
        raise OutputError(f"{option} {path}: no folder {target.parent} (create it first)")
    _probe_folder(target.parent, option, path)


def check_output_folder(path: Path | None, option: str) -> None:
    """Before any work: fail when ``path`` cannot be (or become) a folder that files can be written in."""
    if path is None:
        return
    from deformap.errors import OutputError

    if path.exists() and not path.is_dir():
        raise OutputError(f"{option} {path}: exists and is not a folder")
    _probe_folder(path, option, path)


def check_plot_file(path: Path | None, option: str = "--plot") -> None:
    """Before any work: the figure file must be writable and its extension a known format
    (.png, .pdf, .svg); anything else is an :class:`~deformap.errors.OutputError`."""
    if path is None:
        return
    from deformap.errors import OutputError
    from deformap.plotting import figure_format

    try:
        figure_format(path)
    except OutputError as exc:
        raise OutputError(f"{option} {exc}") from None
    check_output_file(path, option)


def _file_key(path: Path) -> tuple[int, int] | str:
    """What identifies the file a path names: device and inode when it exists, else where it would land."""
    import os

    try:
        st = os.stat(path)
    except OSError:  # does not exist yet
        return os.path.realpath(path)
    return (st.st_dev, st.st_ino)


def image_source_inputs(sources: Sequence[str | Path]) -> list[Path]:
    """Every file an image argument (folders, list files, image files) makes a command read: the
    list files themselves and every image they or the folders name, for :func:`check_distinct_paths`."""
    from deformap.features.images import list_images

    named = [Path(s) for s in sources if Path(s).is_file()]
    return named + [ref.path for ref in list_images(sources)]


def check_distinct_paths(inputs: Mapping[str, Path | Sequence[Path] | None],
                         outputs: dict[str, Path | None]) -> None:
    """Before any work: no output may be one of the command's inputs (it would be overwritten
    with the result) or another output. ``inputs`` and ``outputs`` map a label (the argument or
    option, e.g. ``"QUERY"``, ``"--out"``) to its path, or for inputs to every path it reads (an
    image folder's members, see :func:`image_source_inputs`); ``None`` entries are skipped.
    Character devices and FIFOs (``/dev/null``, ``/dev/stdout``) may appear more than once."""
    import stat

    from deformap.errors import OutputError

    def is_stream(p: Path) -> bool:
        try:
            mode = p.stat().st_mode
        except OSError:
            return False
        return stat.S_ISCHR(mode) or stat.S_ISFIFO(mode)

    outs = [(label, p) for label, p in outputs.items() if p is not None]
    read: dict[tuple[int, int] | str, tuple[str, Path]] = {}
    for label, given in inputs.items():
        for src in ([given] if isinstance(given, Path) else given or []):
            read.setdefault(_file_key(src), (label, src))
    for i, (out_label, out) in enumerate(outs):
        if is_stream(out):
            continue
        key = _file_key(out)
        if key in read:
            in_label, src = read[key]
            raise OutputError(f"{out_label} {out}: is the input {in_label} {src}; "
                              "refusing to overwrite an input (choose another output name)")
        for other_label, other in outs[i + 1:]:
            if _file_key(other) == key:
                raise OutputError(f"{out_label} {out}: is also given as {other_label}; each output needs its own file")


class RegistryChoice(click.Choice):
    """``click.Choice`` over a registry's names, read when the option is shown or parsed (not
    when the command is defined), so a name registered later is offered too."""

    def __init__(self, names: Callable[[], tuple[str, ...]]) -> None:  # no fixed list: see ``choices``
        self._names = names
        self.case_sensitive = True

    @property
    def choices(self) -> tuple[str, ...]:  # type: ignore[override]
        return self._names()

    @choices.setter
    def choices(self, _value: Any) -> None:  # click's Choice.__init__ assigns it; the registry decides
        pass


class RegistryHelpOption(click.Option):
    """An option whose help lists each registered name with its one-line description."""

    def __init__(self, *args: Any, listing: Callable[[], list[tuple[str, str]]], lead: str = "",
                 **kwargs: Any) -> None:
        self._listing, self._lead = listing, lead
        super().__init__(*args, **kwargs)

    @property
    def help(self) -> str:  # type: ignore[override]
        return self._lead + "; ".join(f"{name}: {description}" for name, description in self._listing()) + "."

    @help.setter
    def help(self, _value: Any) -> None:
        pass


def _method_names() -> tuple[str, ...]:
    from deformap.methods import method_names

    return method_names()


def _method_listing() -> list[tuple[str, str]]:
    from deformap.methods import get_method, method_names

    return [(n, get_method(n).description) for n in method_names()]


def method_option(default: str, lead: str = "") -> Any:
    """Add ``--method NAME``: one of the registered methods (the help lists them)."""
    return click.option("--method", cls=RegistryHelpOption, listing=_method_listing, lead=lead,
                        type=RegistryChoice(_method_names), default=default, show_default=True)


def _source_names() -> tuple[str, ...]:
    from deformap.experiment.sources import data_source_names

    return data_source_names()


def _source_listing() -> list[tuple[str, str]]:
    from deformap.experiment.sources import data_source_names, get_data_source

    return [(n, get_data_source(n).description) for n in data_source_names()]


def data_source_option(default: str, lead: str = "") -> Any:
    """Add ``--data NAME``: one of the registered benchmark data sources (the help lists them)."""
    return click.option("--data", cls=RegistryHelpOption, listing=_source_listing, lead=lead,
                        type=RegistryChoice(_source_names), default=default, show_default=True)
