"""PCA of image descriptors, fitted on the reference map (docs/design.md, "Retrieval", PCA).

Pure computation on arrays: descriptors in, a frozen projection out. The fit is exact (the leading
eigenpairs of the smaller of the two scatter matrices: the N x N Gram matrix when N <= D),
deterministic, and fixes each component's sign so that repeated fits agree bit for bit.

Cost (docs/retrieval.md, "The PCA"): forming the scatter matrix is one matrix product; a dense
symmetric eigensolver then reduces the whole m x m matrix to tridiagonal form (O(m^3), about 1 s
for m = 2,600) however few eigenpairs are wanted, while a Lanczos solver (ARPACK through
``scipy.sparse.linalg.eigsh``) needs only matrix-vector products for a few leading ones. So the
fit uses Lanczos for up to ``_LANCZOS_MAX_DIM`` directions of a large matrix and the dense solver
otherwise; both give the same directions to float32 rounding, hence the same codes. For the
approximate front-ends, whose candidates are re-ranked on the full descriptors,
:func:`fit_subspace` gives the leading subspace by a randomized range finder without the scatter
matrix at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray
from threadpoolctl import threadpool_limits

# Eigenvalues below this fraction of the largest are treated as zero variance: their
# components carry no information (fewer distinct reference images than dimensions). The fit
# runs in float32, whose rounding leaves null eigenvalues near 1e-7 of the largest; the tolerance
# sits well above that (a direction this weak has 0.3% of the top one's spread).
_RELATIVE_EIGEN_TOL = 1e-5

# Lanczos pays off for few directions of a large matrix (measured, docs/retrieval.md: 20 of a
# 2,600 x 2,600 Gram matrix 5-8x faster than the dense solver; at 128 directions it is slower).
_LANCZOS_MAX_DIM = 64
_LANCZOS_MIN_SIZE = 256

# Rows projected per float64 block by Pca.transform (4 MiB of a 512-d descriptor block).
_TRANSFORM_ROWS = 1024


@dataclass(frozen=True, eq=False)
class Pca:
    """A fitted PCA projection.

    Attributes:
        mean: (D,) float32 mean of the descriptors it was fitted on.
        components: (D, k) float32 orthonormal principal directions, by decreasing variance;
            a zero column where the fitted data had no variance left.
        variances: (k,) float64 variance of the fitted data along each direction.
    """

    mean: NDArray[np.float32]
    components: NDArray[np.float32]
    variances: NDArray[np.float64]

    @property
    def dim(self) -> int:
        """Output dimension k."""
        return int(self.components.shape[1])

    def transform(self, descriptors: ArrayLike) -> NDArray[np.float32]:
        """Project (N, D) descriptors to (N, k) PCA coordinates (centred on the fitted mean).

        Accumulated in float64 and rounded to float32, so a row's coordinates do not depend on the
        other rows of the batch: a float32 product's rounding does (BLAS kernels block rows
        differently; measured 3.6e-7 between a row alone and in a batch of 400 on Haswell), and
        codes thresholded on the coordinates must agree for copies of one image. In float64 the
        batch effect is ~1e-13 of a coordinate, below float32's rounding: at most one float32 step.
        """
        x = np.asarray(descriptors, dtype=np.float32)
        out = np.empty((x.shape[0], self.dim), dtype=np.float32)
        mean, components = self.mean.astype(np.float64), self.components.astype(np.float64)
        for start in range(0, x.shape[0], _TRANSFORM_ROWS):  # bounded float64 copies, not one per image
            block = x[start:start + _TRANSFORM_ROWS].astype(np.float64) - mean
            out[start:start + _TRANSFORM_ROWS] = block @ components
        return out

    @property
    def nbytes(self) -> int:
        """Memory held by the projection, in bytes."""
        return int(self.mean.nbytes + self.components.nbytes + self.variances.nbytes)


def leading_eigenpairs(scatter: NDArray[np.float32], dim: int) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """The ``dim`` largest eigenvalues (descending) and eigenvectors (columns) of a symmetric
    positive semi-definite (m, m) matrix.

    Lanczos (ARPACK, restarted to convergence at machine precision, from a fixed start vector so
    that the result is deterministic) when ``dim <= _LANCZOS_MAX_DIM`` and ``m`` is large enough;
    the dense solver (LAPACK ``syevr`` on the wanted index range) otherwise or if Lanczos fails
    to converge.
    """
    m = scatter.shape[0]
    if dim <= _LANCZOS_MAX_DIM and m >= _LANCZOS_MIN_SIZE and 4 * dim < m:
        from scipy.sparse.linalg import ArpackNoConvergence, eigsh

        # Not the all-ones vector: it lies in the null space of a centred Gram matrix.
        start = np.random.default_rng(0).standard_normal(m).astype(scatter.dtype)
        try:
            # One BLAS thread: ARPACK's matrix-vector products (m^2 values each) are too small to
            # share, and a second thread spins on them (measured 5x the CPU time with 2 threads).
            with threadpool_limits(limits=1, user_api="blas"):
                eigval, eigvec = eigsh(scatter, k=dim, which="LA", v0=start, tol=0)
        except ArpackNoConvergence:
            pass
        else:
            order = np.argsort(-eigval, kind="stable")
            return eigval[order].astype(np.float64), np.ascontiguousarray(eigvec[:, order])
    eigval, eigvec = scipy.linalg.eigh(scatter, subset_by_index=(m - dim, m - 1), driver="evr")
    return eigval[::-1].astype(np.float64), np.ascontiguousarray(eigvec[:, ::-1])


def fit_pca(descriptors: ArrayLike, dim: int) -> Pca:
    """Fit a ``dim``-dimensional PCA on (N, D) descriptors (the reference map's).

    With N <= D the N x N Gram matrix of the centred data is decomposed (dual PCA) and the
    directions are recovered as ``X^T u / sqrt(lambda)``; otherwise the D x D scatter matrix is.
    Only the ``dim`` leading eigenpairs are computed (:func:`leading_eigenpairs`). Each direction's sign is chosen so that its
    largest-magnitude entry is positive. Requires ``1 <= dim <= min(N, D)``; callers check the
    inputs and raise a domain error first (see :func:`deformap.retrieval.index.build_index`).
    """
    mean, xc = _centred(descriptors, dim)
    n, d = xc.shape
    # float32 throughout: the descriptors are float32, so a float64 eigensolver would only refine
    # the eigenvectors of an already rounded scatter matrix, at twice the cost.
    if n <= d:
        _, eigvec = leading_eigenpairs(xc @ xc.T, dim)
        components = (xc.T @ eigvec).astype(np.float64)
        # |X^T u| = sqrt(lambda): normalising recovers the unit direction, and a null direction
        # (rounding noise only) is recognised by its tiny norm instead of being blown up.
        spread = np.einsum("ij,ij->j", components, components)
    else:
        eigval, eigvec = leading_eigenpairs(xc.T @ xc, dim)
        components = eigvec.astype(np.float64)
        spread = eigval.astype(np.float64)
    return _finished(mean, components, spread, n)


def _centred(descriptors: ArrayLike, dim: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The (N, D) descriptors' mean and the centred float32 copy, after checking
    ``1 <= dim <= min(N, D)``."""
    x = np.asarray(descriptors, dtype=np.float32)
    n, d = x.shape
    if not 1 <= dim <= min(n, d):
        raise ValueError(f"PCA dimension {dim} needs at least that many samples and features, got {x.shape}")
    mean = x.mean(axis=0, dtype=np.float64).astype(np.float32)
    return mean, x - mean


def _finished(mean: NDArray[np.float32], components: NDArray[np.float64], spread: NDArray[np.float64],
              n: int) -> Pca:
    """A read-only :class:`Pca` from (D, dim) unnormalised directions and their spreads (sums of
    squares along them): unit directions, null ones (spread at rounding level) zeroed, each signed
    so that its largest-magnitude loading is positive, variances over ``n - 1``."""
    spread = np.clip(spread, 0.0, None)
    live = spread > _RELATIVE_EIGEN_TOL * max(float(spread.max()), np.finfo(np.float64).tiny)
    norms = np.sqrt(np.einsum("ij,ij->j", components, components))
    components = np.where(live, components / np.where(norms > 0, norms, 1.0), 0.0)
    pivot = np.abs(components).argmax(axis=0)
    signs = np.sign(components[pivot, np.arange(components.shape[1])])
    components = components * np.where(signs == 0, 1.0, signs)
    variances = np.where(live, spread, 0.0) / max(n - 1, 1)
    comps32 = np.ascontiguousarray(components, dtype=np.float32)
    for arr in (mean, comps32, variances):
        arr.setflags(write=False)
    return Pca(mean=mean, components=comps32, variances=variances)


def _orthonormal(matrix: NDArray[np.float32]) -> NDArray[np.float32]:
    """An orthonormal basis of a tall matrix's columns (reduced QR), on one BLAS thread."""
    with threadpool_limits(limits=1, user_api="blas"):
        basis, _ = np.linalg.qr(matrix)
    return basis


def fit_subspace(descriptors: ArrayLike, dim: int, power_iterations: int = 2, oversample: int = 16,
                 seed: int = 0) -> Pca:
    """An approximate ``dim``-dimensional PCA of (N, D) descriptors by a randomized range finder
    with ``power_iterations`` subspace iterations and a Rayleigh-Ritz step (Halko, Martinsson and
    Tropp, SIAM Review 2011, algorithms 4.4 and 5.1).

    For front-ends that search candidates by L2 in the projected space and re-rank them on the
    full descriptors, what matters is the subspace (L2 in it does not depend on the basis), and the
    range finder captures nearly the variance of the exact leading subspace at the cost of a few
    products with (N, dim + oversample) matrices, without forming a scatter matrix. Deterministic:
    the Gaussian test matrix is drawn from ``seed``. Directions are sorted by variance and signed
    like :func:`fit_pca`'s. Requires ``1 <= dim <= min(N, D)``.
    """
    mean, xc = _centred(descriptors, dim)
    n, d = xc.shape
    width = min(dim + oversample, n, d)
    test = np.random.default_rng(seed).standard_normal((d, width)).astype(np.float32)
    # The (N, width) QR factorisations and the (width, width) eigensolver are small: on one BLAS
    # thread, since a second one only spins on them (measured on the loaded 2-core machine: one QR
    # of the 2,600 x 144 sample took 2.3 s of CPU with 2 threads, 0.02 s with one); the large
    # products keep the process's threads.
    basis = _orthonormal(xc @ test)  # (N, width): an orthonormal basis of the sampled range
    for _ in range(power_iterations):  # re-orthonormalised each time: float32 loses small directions
        basis = _orthonormal(xc @ (xc.T @ basis))
    small = (basis.T @ xc).astype(np.float64)  # (width, D): the data in the found basis
    with threadpool_limits(limits=1, user_api="blas"):
        eigval, eigvec = np.linalg.eigh(small @ small.T)
    eigval, eigvec = eigval[::-1][:dim], eigvec[:, ::-1][:, :dim]
    components = small.T @ eigvec  # (D, dim), column norms sqrt(eigval)
    spread = np.clip(eigval, 0.0, None)
    return _finished(mean, components, spread, n)
