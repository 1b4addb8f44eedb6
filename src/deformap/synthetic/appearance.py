"""Simulated image descriptors: what a forward camera at a pose would give a DCNN (docs/design.md, "Benchmark").

The model is procedural: it is defined for any pose in the plane, with no stored map of the
world, so it applies as well to the synthetic campus as to real trajectories a few kilometres
wide (NCLT GPS, KITTI). Every quantity comes from seeded hashes of lattice cells, so the same
place always looks the same for the same seed, wherever and whenever it is asked for.

How a descriptor is made, for a pose ``(x, y, θ)`` (world frame, metres, radians) in season ``s``:

1. **View point.** The camera looks forward: the scene is read at ``v = (x, y) + look_ahead_m ·
   (cos θ, sin θ)``.
2. **Place.** A smooth latent field over the plane, ``latent_dim`` channels of unit variance:
   value noise on a lattice of ``place_cell_m`` (hashed Gaussian vectors at the lattice vertices,
   smoothstep-blended, renormalised to unit variance), summed over ``place_layers`` lattices turned
   and shifted against each other so that it has no preferred axis. Its correlation falls to zero
   at a lag of about one to 1.4 cells, so poses a few metres apart look alike and places
   decorrelate over 10-20 m. Each lattice vertex holds three vectors ``A, B, C``; the view is
   ``P = (A + γ (cos θ · B + sin θ · C)) / sqrt(1 + γ²)`` with ``γ = heading_weight``, so the look
   depends smoothly on heading and opposite views correlate only ``(1 - γ²) / (1 + γ²)`` (before the
   look-ahead moves them further apart).
3. **Season.** Another field of the same form, drawn afresh for each season (lattice
   ``season_cell_m``): ``own = sqrt(1 - ρ) P + sqrt(ρ) S_s`` with ``ρ = season_change``, so every
   place changes its look with the season, place by place, and the same place in two seasons
   keeps a latent correlation of ``1 - ρ``.
4. **Perceptual aliasing.** A coarse lattice (``alias_cell_m``) marks a fraction
   ``alias_fraction`` of its vertices as *repeated places*: each takes one of ``alias_prototypes``
   shared prototypes (repeated architecture, identical car parks), itself of the ``A, B, C`` form
   and changing with the season only by ``prototype_season_change``. Near a marked vertex the
   latent is pulled towards its prototype with weight ``alias_weight``, so distant places holding
   the same prototype look alike when seen in similar directions, and look alike across seasons
   more than ordinary places do; this is what makes some of the most confident cross-season
   matches wrong, as with real DCNN features.
5. **Image.** Per-image noise ``image_noise`` (Gaussian, in latent units) is added; a fixed seeded
   random projection ``W`` (``latent_dim × descriptor_dim``, entries ``N(0, 1/latent_dim)``) maps
   the latent to ``descriptor_dim`` units, and ``ReLU(· + activation_bias)`` makes the descriptor
   non-negative and sparse like AlexNet fc6 activations.

Calibration (docs/design.md, "Benchmark"; retrieval statistics only, never a matching method's result).
:func:`deformap.experiment.calibration.benchmark_task_report` measures on the synthetic
benchmark's own task pairs (those ``deformap bench --build DIR --data synthetic`` writes: loop-less
pieces of up to 400 m, 10 per ordered cross-season session pair) with the pipeline's own
retrieval (hash path: PCA 128, 20-bit codes, Hamming radius 1, bucket cap 100): the share of the
K = 10 seeds within D = 10 m in ground truth (target 40-60%, the paper's naive P@1 being 0.54),
beside it the same for exact L2 and single-image recall@1 (nearest reference image within 10 m,
over query images with a reference pose within 10 m). The earlier calibration, brute force on
full sessions and 300 m windows (still :func:`calibration_report`), had put the band's middle
there but gave 0.85 hash-path seed precision on the benchmark's tasks of world 0, so the model
was recalibrated on the tasks. Sweep (hash seed precision on every 4th task of worlds 0 / 1,
from ``season_change`` 0.5, ``alias_fraction`` 0.2): alias 0.35: 0.79 / 0.59; alias 0.5:
0.74 / 0.54; season 0.7: 0.76 / 0.62; season 0.7 + alias 0.35: 0.78 / 0.52; season 0.8:
0.67 / 0.42; season 0.8 + alias 0.5: 0.72 / 0.51; then season 0.85 on all tasks of worlds 0-2:
0.62 / 0.49 / 0.66 (no better than 0.8, lower recall). Kept: ``season_change`` 0.8, the rest
unchanged. ``python -m deformap.experiment.calibration --tasks --seed N`` printed (all tasks,
4,096-d)::

    | world seed | tasks | seed precision (hash) | seed precision (brute force) | recall@1 |
    | 0          | 120   | 0.67 | 0.67 | 0.47 |
    | 1          |  85   | 0.45 | 0.49 | 0.37 |
    | 2          |  64   | 0.66 | 0.73 | 0.39 |
    | 3          | 120   | 0.55 | 0.61 | 0.40 |
    | mean       |       | 0.58 | 0.62 | 0.41 |

The mean over worlds 0-3 is in the band, worlds 0 and 2 above it: the ten seeds of a task
cluster on a few neighbouring poses, so a task is nearly all right or all wrong and a world's
figure varies by about ±0.1. Raising the season change further lowers recall@1 but hardly
the seed precision (the most confident matches survive it); the aliasing share moves it
inconsistently between worlds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.errors import ConfigError

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_TWO32 = float(2**32)

# Hash channels: independent random streams of the model.
_PLACE, _SEASON, _ALIAS_MARK, _ALIAS_ID, _PROTO, _PROTO_SEASON, _LAYER = range(7)
_CHUNK = 4096  # poses per block in describe(): bounds memory for long trajectories


@dataclass(frozen=True)
class AppearanceParams:
    """Parameters of the appearance model (see the module docstring for the model)."""

    descriptor_dim: int = 4096
    """Length of each descriptor (AlexNet fc6 has 4,096 units)."""
    latent_dim: int = 128
    """Channels of the latent scene field before the projection."""
    place_cell_m: float = 12.0
    """Lattice spacing of the place field (metres): places decorrelate over about 1-1.4 cells."""
    place_layers: int = 3
    """Lattices (turned and shifted) summed into the place field, so it has no preferred axis."""
    look_ahead_m: float = 5.0
    """The camera reads the scene this far ahead along its heading (metres)."""
    heading_weight: float = 1.5
    """γ: weight of the heading-dependent part; opposite views correlate (1-γ²)/(1+γ²) = -0.38 at 1.5."""
    season_change: float = 0.8
    """ρ: share of a place's latent variance that is redrawn in each season."""
    season_cell_m: float = 12.0
    """Lattice spacing of the seasonal change field (metres)."""
    alias_fraction: float = 0.2
    """Share of the alias lattice's vertices that are repeated places (hold a shared prototype)."""
    alias_cell_m: float = 25.0
    """Lattice spacing of the aliasing field (metres): the size of a repeated place."""
    alias_prototypes: int = 6
    """Number of distinct prototypes the repeated places share."""
    alias_weight: float = 1.0
    """Share of the latent variance taken by the prototype at the centre of a repeated place."""
    prototype_season_change: float = 0.1
    """Share of a prototype's latent variance redrawn in each season (repeated places are stabler)."""
    image_noise: float = 0.3
    """Standard deviation of the per-image latent noise (the signal has unit variance per channel)."""
    activation_bias: float = -0.5
    """Added before the ReLU; -0.5 leaves about 30% of the units active, like fc6."""

    def __post_init__(self) -> None:
        for name in ("descriptor_dim", "latent_dim", "place_layers", "alias_prototypes"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"appearance field '{name}': must be a positive integer, got {value!r}")
        for name in ("place_cell_m", "season_cell_m", "alias_cell_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"appearance field '{name}': must be a positive number, got {value!r}")
        for name in ("look_ahead_m", "heading_weight", "image_noise"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value >= 0):
                raise ConfigError(f"appearance field '{name}': must be non-negative, got {value!r}")
        for name in ("season_change", "alias_fraction", "alias_weight", "prototype_season_change"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise ConfigError(f"appearance field '{name}': must be in [0, 1], got {value!r}")
        if not isinstance(self.activation_bias, (int, float)) or not np.isfinite(self.activation_bias):
            raise ConfigError(f"appearance field 'activation_bias': must be a finite number, got {self.activation_bias!r}")


# -- seeded hashing ------------------------------------------------------------------------------


def _mix(h: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """The splitmix64 finaliser: a bijective scramble of 64-bit integers."""
    h = h ^ (h >> np.uint64(30))
    h = h * _M1
    h = h ^ (h >> np.uint64(27))
    h = h * _M2
    return h ^ (h >> np.uint64(31))


def _u64(values: NDArray[np.integer] | int) -> NDArray[np.uint64]:
    return np.atleast_1d(np.asarray(values, dtype=np.int64)).view(np.uint64)


def _hash(seed: int, *parts: NDArray[np.integer] | int) -> NDArray[np.uint64]:
    """A 64-bit hash of the seed and integer arrays (broadcast together)."""
    with np.errstate(over="ignore"):
        h = _mix(_u64(seed) + _GOLDEN)
        for p in parts:
            h = _mix(h ^ (_u64(p) * _GOLDEN))
    return h


def _uniform(h: NDArray[np.uint64]) -> NDArray[np.float64]:
    """Uniform numbers in (0, 1) from hashes."""
    return ((h >> np.uint64(11)).astype(np.float64) + 0.5) / float(2**53)


def _gaussians(keys: NDArray[np.uint64], count: int) -> NDArray[np.float64]:
    """(..., count) standard normal numbers from each key (Box-Muller on two 32-bit halves)."""
    with np.errstate(over="ignore"):
        h = _mix(keys[..., None] ^ ((np.arange(1, count + 1, dtype=np.uint64)) * _M1))
    u1 = ((h >> np.uint64(32)).astype(np.float64) + 0.5) / _TWO32
    u2 = ((h & np.uint64(0xFFFFFFFF)).astype(np.float64) + 0.5) / _TWO32
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


# -- lattice fields ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Lattice:
    """A square lattice of spacing ``cell_m`` turned by ``angle`` and shifted by ``offset`` cells."""

    cell_m: float
    angle: float
    offset: tuple[float, float]

    def corners(self, points: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """Lattice indices (N, 4) ix, iy of the cell corners around each point and their
        smoothstep blending weights (N, 4), summing to one."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        g = np.column_stack([c * points[:, 0] + s * points[:, 1], -s * points[:, 0] + c * points[:, 1]])
        g = g / self.cell_m + np.asarray(self.offset)
        i0 = np.floor(g)
        f = g - i0
        f = f * f * (3.0 - 2.0 * f)
        fx, fy = f[:, 0:1], f[:, 1:2]
        w = np.hstack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
        i0 = i0.astype(np.int64)
        ix = i0[:, 0:1] + np.array([0, 1, 0, 1])
        iy = i0[:, 1:2] + np.array([0, 0, 1, 1])
        return ix, iy, w


def _vertex_vectors(keys: NDArray[np.uint64], components: int, dim: int) -> NDArray[np.float64]:
    """(..., components, dim) Gaussian vectors for each vertex key, computed once per distinct key."""
    uniq, inverse = np.unique(keys.ravel(), return_inverse=True)
    comp = np.arange(components, dtype=np.uint64)
    with np.errstate(over="ignore"):
        comp_keys = _mix(uniq[:, None] ^ ((comp + np.uint64(1)) * _M2))
    vec = _gaussians(comp_keys, dim)  # (U, components, dim)
    return vec[inverse].reshape(*keys.shape, components, dim)


def _heading_view(vectors: NDArray[np.float64], heading: NDArray[np.float64], gamma: float) -> NDArray[np.float64]:
    """``(A + γ (cos θ B + sin θ C)) / sqrt(1 + γ²)`` for (N, 3, L) vectors ``A, B, C``: unit variance."""
    return (vectors[:, 0] + gamma * (np.cos(heading)[:, None] * vectors[:, 1] + np.sin(heading)[:, None] * vectors[:, 2])
            ) / np.sqrt(1.0 + gamma**2)


class AppearanceModel:
    """A seeded appearance model: the same ``(params, seed)`` gives the same world look everywhere."""

    def __init__(self, params: AppearanceParams, seed: int) -> None:
        if not isinstance(params, AppearanceParams):
            raise ConfigError(f"appearance: expected AppearanceParams, got {type(params).__name__}")
        self.params = params
        self.seed = int(seed) & 0x7FFFFFFFFFFFFFFF
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xA11CE]))
        self._place = tuple(
            _Lattice(params.place_cell_m, float(rng.uniform(0, np.pi / 2)), tuple(rng.uniform(0, 1, 2)))
            for _ in range(params.place_layers)
        )
        self._season = _Lattice(params.season_cell_m, float(rng.uniform(0, np.pi / 2)), tuple(rng.uniform(0, 1, 2)))
        self._alias = _Lattice(params.alias_cell_m, float(rng.uniform(0, np.pi / 2)), tuple(rng.uniform(0, 1, 2)))
        self.projection = (rng.standard_normal((params.latent_dim, params.descriptor_dim))
                           / np.sqrt(params.latent_dim)).astype(np.float32)
        """(latent_dim, descriptor_dim) fixed random projection to descriptor space."""

    # -- latent scene ------------------------------------------------------------------------

    def _field(self, lattice: _Lattice, points: NDArray[np.float64], *channel: int) -> NDArray[np.float64]:
        """(N, 3, L) value noise of unit variance: blended vertex vectors ``A, B, C``."""
        ix, iy, w = lattice.corners(points)
        vec = _vertex_vectors(_hash(self.seed, *channel, ix, iy), 3, self.params.latent_dim)  # (N, 4, 3, L)
        out = np.einsum("nk,nkcl->ncl", w, vec)
        return out / np.sqrt((w**2).sum(axis=1))[:, None, None]

    def latent(self, world_poses: NDArray[np.float64], season: int) -> NDArray[np.float64]:
        """(N, latent_dim) noise-free latent scene of each pose in ``season`` (unit variance per channel)."""
        p = self.params
        poses = np.asarray(world_poses, dtype=np.float64)
        heading = poses[:, 2]
        view = poses[:, :2] + p.look_ahead_m * np.column_stack([np.cos(heading), np.sin(heading)])
        gamma = p.heading_weight

        place = sum(self._field(lat, view, _PLACE, _LAYER + k) for k, lat in enumerate(self._place))
        place = _heading_view(place / np.sqrt(len(self._place)), heading, gamma)
        seasonal = _heading_view(self._field(self._season, view, _SEASON, season), heading, gamma)
        own = np.sqrt(1.0 - p.season_change) * place + np.sqrt(p.season_change) * seasonal

        # Repeated places: marked alias-lattice vertices pull the latent towards their prototype.
        ix, iy, w = self._alias.corners(view)
        marked = _uniform(_hash(self.seed, _ALIAS_MARK, ix, iy)) < p.alias_fraction  # (N, 4)
        if not marked.any() or p.alias_weight == 0.0:
            return own
        proto_id = (_hash(self.seed, _ALIAS_ID, ix, iy) % np.uint64(p.alias_prototypes)).astype(np.int64)
        base = _vertex_vectors(_hash(self.seed, _PROTO, proto_id), 3, p.latent_dim)
        change = _vertex_vectors(_hash(self.seed, _PROTO_SEASON, season, proto_id), 3, p.latent_dim)
        proto = np.sqrt(1.0 - p.prototype_season_change) * base + np.sqrt(p.prototype_season_change) * change
        wm = w * marked
        mass = wm.sum(axis=1)  # 1 at a marked vertex, 0 away from all
        # Unit variance of the blend: neighbouring vertices holding the same prototype add up coherently.
        same = proto_id[:, :, None] == proto_id[:, None, :]
        norm = np.sqrt(np.einsum("nk,nj,nkj->n", wm, wm, same))
        # Prototypes look the same from every direction (only their A vector is used), so a
        # repeated place is confused with its twins whichever way the roads through them run.
        alias = np.einsum("nk,nkl->nl", wm, proto[:, :, 0]) / np.where(norm > 0, norm, 1.0)[:, None]
        a = np.clip(p.alias_weight * mass, 0.0, 1.0)[:, None]
        return np.sqrt(1.0 - a) * own + np.sqrt(a) * alias

    # -- descriptors -------------------------------------------------------------------------

    def describe(self, world_poses: np.ndarray, season: int, rng: np.random.Generator) -> np.ndarray:
        """(N,3) world-frame poses (m, rad) -> (N, descriptor_dim) float32 descriptors.

        Args:
            world_poses: (N, 3) poses ``(x, y, θ)`` in the world frame, metres and radians.
            season: season index (any integer; each gives an independent seasonal change).
            rng: source of the per-image noise.

        Returns:
            Non-negative float32 descriptors, one row per pose.
        """
        poses = np.asarray(world_poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ConfigError(f"appearance: world_poses must have shape (N, 3), got {poses.shape}")
        if poses.size and not np.isfinite(poses).all():
            raise ConfigError("appearance: world_poses contain non-finite values")
        out = np.empty((poses.shape[0], self.params.descriptor_dim), dtype=np.float32)
        for start in range(0, poses.shape[0], _CHUNK):
            block = poses[start : start + _CHUNK]
            z = self.latent(block, int(season))
            z = z + self.params.image_noise * rng.standard_normal(z.shape)
            act = z.astype(np.float32) @ self.projection
            act += np.float32(self.params.activation_bias)
            np.maximum(act, 0.0, out=act)
            out[start : start + len(block)] = act
        return out
