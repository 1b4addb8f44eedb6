"""Map-matching methods: each is a function ``(query, reference, retrieval, config) ->
RankedHypotheses`` registered in :mod:`deformap.methods.registry`.

To add a method, write one module in this package that registers its function with
``@register_method(name, description)``: it is imported with the package
(:func:`deformap.plugins.import_package_modules`), and the command line, the demo, the benchmark,
its report and its figures then list it, after the built-in methods below.
"""

from deformap.methods.registry import (
    MethodFunction,
    MethodSpec,
    get_method,
    method_names,
    register_method,
    run_method,
    unregister_method,
)
from deformap.methods.result import RankedHypotheses
from deformap.methods.run_state import MethodRun, rank_by_score

# Registered methods, in the order they are listed everywhere (one import line per method module).
from deformap.methods.paper import multiple, naive, single  # noqa: E402  (registers naive, single, multiple)
# The baselines' modules keep their module names (deformap.methods.pcm is the module, its function
# deformap.methods.pcm.pcm), so their helpers stay importable.
from deformap.methods import pcm, gnc  # noqa: E402,F401  (registers pcm, gnc)
from deformap.methods.robust import robust  # noqa: E402  (registers robust)
from deformap.plugins import import_package_modules  # noqa: E402

import_package_modules(__name__, __path__)  # a contributor's method module registers itself

__all__ = [
    "MethodFunction", "MethodRun", "MethodSpec", "RankedHypotheses", "get_method", "method_names", "multiple",
    "naive", "rank_by_score", "register_method", "robust", "run_method", "single", "unregister_method",
]
