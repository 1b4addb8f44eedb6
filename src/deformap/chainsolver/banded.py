"""The factorisations of the chain solver's reduced system (:mod:`deformap.chainsolver`): dense
Cholesky for small systems, a banded Cholesky after a reverse Cuthill-McKee ordering of the
endpoint blocks for large ones, and the general sparse LU when the band would be too wide.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpbtrf, dpbtrs
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee

FloatArray = NDArray[np.float64]


class BlockPattern(Protocol):
    """What :meth:`Band.of` reads of a reduced system (a :class:`deformap.chainsolver.reduced.Plan`):
    its size, the block couplings and where each binary factor's endpoints land."""

    dim: int
    couplings: tuple[NDArray[np.intp], NDArray[np.intp]]
    fa: NDArray[np.intp]
    fb: NDArray[np.intp]
    gauge: int
    reduced: NDArray[np.intp]


DENSE_MAX_UNKNOWNS = 150
"""Reduced systems up to this many unknowns are factorised dense (LAPACK), larger ones sparse."""
BAND_MAX_WIDTH = 240
"""Largest half-bandwidth (unknowns) of a large reduced system, after the reverse Cuthill-McKee
ordering of its blocks, that is factorised as a band (LAPACK ``dpbtrf``: O(n·w²)); a wider one
(loops that tie far-apart stretches of the chains together) goes to the general sparse LU."""


@dataclass(frozen=True, eq=False)
class Band:
    """Where a large reduced system's entries land in LAPACK's lower band storage after a
    symmetric reordering of its blocks that keeps the band narrow (reverse Cuthill-McKee).

    The reduced system of two chains tied by loops is a band once the endpoint blocks are ordered
    along the overlap: each block couples to its chain neighbours and to the blocks its loops
    reach, which lie close in that order. ``index[k]`` is the flat position in the (width + 1, dim)
    band of the k-th entry of the system's lower triangle, which comes from the step's block
    contribution of group ``group[k]`` (J_aᵀWJ_a, J_bᵀWJ_b, J_aᵀWJ_b, J_bᵀWJ_a), entry
    ``local[k] = 9 · factor + (0..8)`` of the plan's factors; ``perm`` maps band rows to the
    system's unknowns.
    """

    dim: int
    width: int
    perm: NDArray[np.intp]
    index: NDArray[np.intp]
    group: NDArray[np.intp]
    local: NDArray[np.intp]

    @classmethod
    def of(cls, plan: BlockPattern) -> Band | None:
        dim, nb = plan.dim, plan.dim // 3
        ba, bb = plan.couplings
        # The block pattern as CSR (both triangles), built directly: rows sorted by a stable sort.
        rows, cols = np.concatenate([ba, bb]), np.concatenate([bb, ba])
        order = np.argsort(rows, kind="stable")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nb))]).astype(np.int32)
        pattern = csr_matrix((np.ones(rows.size, dtype=np.int8), cols[order].astype(np.int32), indptr), shape=(nb, nb))
        block_order = np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), dtype=np.intp)
        where = np.empty(nb, dtype=np.intp)
        where[block_order] = np.arange(nb)
        pa, pb = where[ba], where[bb]
        width = 3 * int(np.abs(pa - pb).max()) + 2 if ba.size else 2
        if width > BAND_MAX_WIDTH:
            return None
        fa, fb, gauge, reduced = plan.fa, plan.fb, plan.gauge, plan.reduced
        i3, j3 = np.arange(9) // 3, np.arange(9) % 3
        # Diagonal blocks (groups J_aᵀWJ_a, J_bᵀWJ_b): their lower triangles.
        tri = np.flatnonzero(i3 >= j3)
        fa_ok, fb_ok = np.flatnonzero(fa != gauge), np.flatnonzero(fb != gauge)
        diag_f = np.concatenate([fa_ok, fb_ok])
        diag_g = np.concatenate([np.zeros(fa_ok.size, dtype=np.intp), np.ones(fb_ok.size, dtype=np.intp)])
        diag_p = where[reduced[np.concatenate([fa[fa_ok], fb[fb_ok]])]]
        # Off-diagonal blocks: of J_aᵀWJ_b (a, b) and J_bᵀWJ_a (b, a), the one below the diagonal.
        off_f = np.flatnonzero((fa != gauge) & (fb != gauge))
        qa, qb = where[reduced[fa[off_f]]], where[reduced[fb[off_f]]]
        a_low = qa > qb
        off_g = np.where(a_low, 2, 3)
        hi, lo = np.where(a_low, qa, qb), np.where(a_low, qb, qa)
        d_row = 3 * diag_p[:, None] + i3[tri][None, :]
        d_col = 3 * diag_p[:, None] + j3[tri][None, :]
        o_row = 3 * hi[:, None] + i3[None, :]
        o_col = 3 * lo[:, None] + j3[None, :]
        index = np.concatenate([((d_row - d_col) * dim + d_col).ravel(), ((o_row - o_col) * dim + o_col).ravel()])
        group = np.concatenate([np.repeat(diag_g, tri.size), np.repeat(off_g, 9)])
        local = np.concatenate([(9 * diag_f[:, None] + tri[None, :]).ravel(), (9 * off_f[:, None] + np.arange(9)[None, :]).ravel()])
        return cls(dim, width, (3 * block_order[:, None] + np.arange(3)).ravel(), index, group, local)

    def positions(self, factors: int, offset: int) -> NDArray[np.intp]:
        """The entries' positions in a batch's flat block contributions (``factors`` binary
        factors in all, this problem's from ``offset``)."""
        return self.group * (9 * factors) + 9 * offset + self.local


def band_solve(mats: FloatArray, band: Band, pos: NDArray[np.intp], rhs: FloatArray, out: FloatArray) -> bool:
    """Solve one large reduced system by a banded Cholesky (its entries at ``pos`` of the flat
    block contributions); False when it is not numerically positive definite or not finite (the
    caller then takes the general sparse LU)."""
    dim = band.dim
    ab = np.bincount(band.index, weights=mats[pos], minlength=(band.width + 1) * dim).reshape(band.width + 1, dim)
    chol, info = dpbtrf(ab, lower=1, overwrite_ab=1)
    if info != 0:
        return False
    sol, info = dpbtrs(chol, rhs[band.perm], lower=1)
    if info != 0 or not np.isfinite(sol).all():
        return False
    out[band.perm] = sol
    return True


def sparse_solve(mats: FloatArray, entries: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
                  dim: int, rhs: FloatArray, out: FloatArray) -> str:
    """Solve one large reduced system from its scattered block entries (sparse LU, minimum
    degree ordering of the symmetric pattern); the solution goes to ``out[:dim]``."""
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import splu

    pos, rows, cols = entries
    data = mats[pos]
    if not (np.isfinite(data).all() and np.isfinite(rhs).all()):
        return "non-finite"
    try:
        out[:dim] = splu(csc_matrix((data, (rows, cols)), shape=(dim, dim)), permc_spec="MMD_AT_PLUS_A").solve(rhs)
    except RuntimeError:  # an exactly singular factor
        return "indeterminate"
    return "ok" if np.isfinite(out[:dim]).all() else "indeterminate"
