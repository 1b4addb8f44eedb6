"""Reading a JSON input file (a config, a match output) with one-line errors naming the file."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any


def read_json(path: Path, error: Callable[[str], Exception], missing: str, not_json: str, unreadable: str) -> Any:
    """The parsed content of ``path``; ``error(f"{path}: ...")`` with ``missing`` when it does not
    exist, ``not_json`` (``{exc}`` replaced by the parser's words) when it is not JSON, and
    ``unreadable`` (followed by the exception) for a folder, an unreadable file or one nested
    too deep to parse."""
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path}: {missing}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{path}: {not_json.format(exc=exc)}") from None
    except (OSError, RecursionError) as exc:
        raise error(f"{path}: {unreadable} ({type(exc).__name__}: {exc})") from None
