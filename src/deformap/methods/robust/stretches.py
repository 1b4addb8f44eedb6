"""Stretches of loops: the streets two sessions drove, one claim each (issue 23, docs/robust.md).

A hypothesis's loops come in stretches: loops chained by neighbours within ``gap_m`` metres of
each other in the travel of both sessions, one street driven by both. The main stretch is the one
spanning most of the query's travel; every other stretch is a separate claim that two places are
one, which a look-alike place makes over a few metres with dozens of loops, and which odometry
kilometres long cannot refute (its drift covariance admits almost any placement). The matcher
(:meth:`deformap.methods.robust.method._Task.standing_stretches`) keeps another stretch only when
it is as well supported as the main one, up to what a match needs: its loops' supported extent
along the query (the verdict's bins of D) reaches the main stretch's, or
``whole_session.min_overlap_m`` (100 m), whichever is less. The merge
(:mod:`deformap.multisession.never_worse`) tests each against the joint map of the main stretches.

Travel distances are metres along each session's own dead reckoning; indices are 0-based.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def stretch_labels(query_travel: NDArray[np.float64], reference_travel: NDArray[np.float64],
                   gap_m: float) -> NDArray[np.int64]:
    """(k,) the stretch of each of k loops given the travel (m) of its query and reference pose
    (module docstring). Label 0 is the main stretch, the one spanning most of the query's travel;
    the others are numbered by their first query pose.

    >>> import numpy as np
    >>> stretch_labels(np.array([0.0, 10, 20, 300, 305]), np.array([0.0, 10, 20, 40, 45]), 20.0).tolist()
    [0, 0, 0, 1, 1]
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    tq = np.asarray(query_travel, dtype=np.float64).reshape(-1)
    tr = np.asarray(reference_travel, dtype=np.float64).reshape(-1)
    if tq.size == 0:
        return np.zeros(0, dtype=np.int64)
    near = (np.abs(tq[:, None] - tq[None, :]) <= gap_m) & (np.abs(tr[:, None] - tr[None, :]) <= gap_m)
    count, labels = connected_components(csr_matrix(near), directed=False)
    low = np.full(count, np.inf)
    high = np.full(count, -np.inf)
    np.minimum.at(low, labels, tq)
    np.maximum.at(high, labels, tq)
    main = int(np.argmax(high - low))
    others = [k for k in np.argsort(low, kind="stable").tolist() if k != main]
    relabel = np.empty(count, dtype=np.int64)
    relabel[main] = 0
    relabel[others] = np.arange(1, count)
    return relabel[labels]
