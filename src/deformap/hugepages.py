"""numpy's transparent-hugepage advice, turned off in deformap's own processes.

numpy asks the kernel for transparent huge pages (``madvise(MADV_HUGEPAGE)``) on every array of
4 MiB or more. Where the kernel's THP ``defrag`` setting is ``madvise`` (a common default), a
fresh allocation with that advice may stall in direct memory compaction, for a time that depends
on how fragmented the machine's memory is at that moment. Retrieval of whole sessions allocates
tens of megabytes per search (a 2,600 x 2,600 distance matrix is 27 MB, the centred queries
43 MB), so its time varied by up to 3x between identical calls. Measured on the idle 2-core
benchmark machine (README, "Steady timings"): whole-session ``deformap match`` (robust, on the
``sequence`` front-end) 5.7-6.7 s wall with the advice, 2.2-3.5 s of it in the kernel, 3.8 s
without; ``exact`` search of whole sessions 0.57-1.39 s against 0.57-0.91 s.

The command line therefore turns the advice off for its process and, through the
``NUMPY_MADVISE_HUGEPAGE`` environment variable that numpy reads at import, for the worker
processes it starts. A user who sets ``NUMPY_MADVISE_HUGEPAGE`` (``1`` to keep the advice) decides
instead. Library callers keep numpy's default: importing deformap changes no global state.
"""

from __future__ import annotations

import os
from collections.abc import Callable

ENVIRONMENT_VARIABLE = "NUMPY_MADVISE_HUGEPAGE"


def _advice_setter() -> Callable[[bool], bool] | None:
    """numpy's switch for the advice (it returns the previous setting), or None where this numpy
    has none (then nothing is changed)."""
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:
        try:
            from numpy.core.multiarray import _set_madvise_hugepage  # numpy < 2
        except ImportError:
            return None
    return _set_madvise_hugepage


def disable_hugepage_advice() -> bool:
    """Turn numpy's hugepage advice off for this process and the processes it starts, unless
    ``NUMPY_MADVISE_HUGEPAGE`` is already set (the user's choice, which numpy applied at import).
    Returns True when this call turned it off."""
    if ENVIRONMENT_VARIABLE in os.environ:
        return False
    setter = _advice_setter()
    if setter is None:
        return False
    os.environ[ENVIRONMENT_VARIABLE] = "0"  # child processes import numpy with the advice off
    setter(False)
    return True
