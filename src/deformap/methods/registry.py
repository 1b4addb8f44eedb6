"""The registry of map-matching methods: every place that lists methods reads it.

A method is a function ``(query, reference, retrieval, config) -> RankedHypotheses`` registered
once under a name with a one-line description::

    @register_method("mine", "my re-ranking, in one line")
    def mine(query, reference, retrieval, config=None): ...

The command line's ``--method`` choices and help, ``deformap demo``, ``deformap bench --run``, the
benchmark report's tables and its figures all take their list of methods from
:func:`method_names`, in registration order. Adding a method is one module in
``deformap/methods/`` plus one import line in ``deformap/methods/__init__.py``.

A method may need another retrieval front-end than the configured one: its ``front_end`` maps the
config to a front-end name, and the task runner runs retrieval once per distinct front-end.

>>> from deformap.methods import method_names
>>> method_names()[:3]
('naive', 'single', 'multiple')
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from deformap.config import Config
from deformap.errors import InputError
from deformap.hypotheses import CorrespondenceSet
from deformap.maps import Map
from deformap.methods.result import RankedHypotheses

MethodFunction = Callable[[Map, Map, CorrespondenceSet, Config], RankedHypotheses]
"""A method: (query map, reference map, retrieval result, config) -> ranked hypotheses."""

FrontEnd = Callable[[Config], str]
"""The name of the retrieval front-end a method needs, given the config."""


def configured_front_end(config: Config) -> str:
    """The retrieval front-end the config asks for (the default of every method)."""
    return config.retrieval.front_end


@dataclass(frozen=True)
class MethodSpec:
    """One registered method.

    Attributes:
        name: what users type (``--method NAME``), and the key of its results.
        function: the method itself (:data:`MethodFunction`).
        description: one line for the command line's help and the docs.
        front_end: the retrieval front-end it runs on, as a function of the config.
    """

    name: str
    function: MethodFunction
    description: str
    front_end: FrontEnd = configured_front_end


_REGISTRY: dict[str, MethodSpec] = {}


def register_method(name: str, description: str,
                    front_end: FrontEnd = configured_front_end) -> Callable[[MethodFunction], MethodFunction]:
    """Decorator registering a method under ``name``; returns the function unchanged.

    Raises:
        ValueError: ``name`` is already registered, empty or not one word (a programming error).
    """
    if not name or not name.replace("-", "").replace("_", "").isalnum() or name != name.lower():
        raise ValueError(f"method name {name!r}: use lower-case letters, digits, '-' or '_'")
    if name in _REGISTRY:
        raise ValueError(f"method {name!r} is already registered")
    if not description or "\n" in description:
        raise ValueError(f"method {name!r}: the description must be one non-empty line")

    def decorate(function: MethodFunction) -> MethodFunction:
        _REGISTRY[name] = MethodSpec(name=name, function=function, description=description, front_end=front_end)
        return function

    return decorate


def unregister_method(name: str) -> None:
    """Remove a registered method (for tests and plugins that register one for a while)."""
    _REGISTRY.pop(name, None)


def method_names() -> tuple[str, ...]:
    """The registered methods' names, in registration order."""
    return tuple(_REGISTRY)


def get_method(name: str) -> MethodSpec:
    """The method registered as ``name``; an unknown name is bad input listing the registered ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InputError(f"method: expected one of {', '.join(_REGISTRY)}, got {name!r}") from None


def run_method(name: str, query: Map, reference: Map, retrieval: CorrespondenceSet,
               config: Config | None = None) -> RankedHypotheses:
    """Run the method registered as ``name`` on one retrieval result."""
    return get_method(name).function(query, reference, retrieval, config or Config())
