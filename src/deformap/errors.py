"""The deformap exception family.

Every error a user can cause is an :class:`InputError` (the CLI exits with code 2 and prints the
message on one line); anything else deriving from :class:`DeformapError` is an internal failure
(exit code 1).
"""

from __future__ import annotations


class DeformapError(Exception):
    """Root of every exception deformap raises on purpose."""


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


class MapValidationError(InputError):
    """A :class:`deformap.maps.Map` built from inconsistent arrays.

    ``field`` names the array, ``problem`` says what is wrong (with the offending index where
    there is one). :func:`deformap.mapfile.load_map` re-raises it as a :class:`MapFileError`.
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
