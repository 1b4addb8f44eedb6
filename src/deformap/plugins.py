"""Finding a contributor's module: every module of a registry's package is imported once.

A method, a retrieval front-end or a trajectory format registers itself when its module is
imported (``@register_method``, ``@register_front_end``, ``register_format``). The packages that
hold them (:mod:`deformap.methods`, :mod:`deformap.retrieval`, :mod:`deformap.io`) call
:func:`import_package_modules` after their built-ins, so a new one is one new module in the
package and no other file changes. Nothing here reads data files.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from collections.abc import Iterable


def import_package_modules(package: str, path: Iterable[str], skip: Iterable[str] = ()) -> list[str]:
    """Import every module and sub-package of ``package`` (its ``__path__``) not imported yet,
    in name order, except those named in ``skip``; returns the names imported now."""
    done = []
    skipped = set(skip)
    for info in sorted(pkgutil.iter_modules(list(path)), key=lambda i: i.name):
        name = f"{package}.{info.name}"
        if info.name.startswith("_") or info.name in skipped or name in sys.modules:
            continue
        importlib.import_module(name)
        done.append(name)
    return done
