"""The deformap exception family.

Every error a user can cause is an :class:`InputError` (the CLI exits with code 2 and prints the
message on one line); anything else deriving from :class:`DeformapError` is an internal failure
(exit code 1).
"""

from __future__ import annotations


def _rebuild(cls: type, args: tuple, state: dict) -> BaseException:
    """Unpickle a deformap error without calling its ``__init__`` (whose signature may differ
    from its ``args``): same class, same message, same attributes."""
    exc = cls.__new__(cls)
    exc.args = args
    exc.__dict__.update(state)
    return exc


class DeformapError(Exception):
    """Root of every exception deformap raises on purpose.

    Every subclass pickles as itself with its message and attributes, so an error raised in a
    worker process reaches the parent unchanged (the default pickling calls ``__init__`` with the
    message alone, which fails for the classes below that take several arguments and turns into
    a ``BrokenProcessPool`` naming nothing).
    """

    def __reduce__(self) -> tuple:
        return (_rebuild, (type(self), self.args, dict(self.__dict__)))


class InputError(DeformapError):
    """Bad input from the user: a file, a field or a parameter value."""


class MapFileError(InputError):
    """A map file that cannot be read, or whose content is invalid.

    The message names the file, the field and the offending value or index.
    """

    def __init__(self, path: str, field: str, problem: str) -> None:
        self.path = path
        self.field = field
        self.problem = problem
        super().__init__(f"{path}: field '{field}': {problem}")


class DescriptorFileError(InputError):
    """A descriptor file (``deformap features`` output) that cannot be read, or whose content is
    invalid. The message names the file, the field and the problem."""

    def __init__(self, path: str, field: str, problem: str) -> None:
        self.path = path
        self.field = field
        self.problem = problem
        super().__init__(f"{path}: field '{field}': {problem}")


class TrajectoryFileError(InputError):
    """A bad line of a trajectory or pose-graph text file (TUM, KITTI, g2o, CSV).

    The message names the file, the 1-based line number (0 when the problem is the whole file),
    the field and the problem: ``poses.txt:12: field 'qw': not a number ('abc')``.
    """

    def __init__(self, path: str, line: int, field: str, problem: str) -> None:
        self.path = path
        self.line = line
        self.field = field
        self.problem = problem
        where = f"{path}:{line}" if line > 0 else f"{path}"
        super().__init__(f"{where}: field '{field}': {problem}")


class MapValidationError(InputError):
    """A :class:`deformap.maps.Map` built from inconsistent arrays.

    ``field`` names the array, ``problem`` says what is wrong (with the offending index where
    there is one). :func:`deformap.io.map.read_map` re-raises it as a :class:`MapFileError`.
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"field '{field}': {problem}")


class ConfigError(InputError):
    """A parameter value outside its valid range."""


class RetrievalError(InputError):
    """Maps that cannot be matched (empty, mismatched descriptor sizes, too few images)."""


class OutputError(InputError):
    """An output path that cannot be written (its folder is a file, missing rights, a folder
    where a file is expected). The message names the path and the reason."""
