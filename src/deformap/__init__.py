"""deformap: deformable map matching for uncertain loop-less robot maps.

The package reads top to bottom:

- ``se2``, ``maps``, ``config``, ``errors``, ``atomic``: geometry, the map type, parameters,
  errors, safe file writing (no upper-layer imports).
- ``io``: every file format, one module each (map, match, descriptors, trajectories, datasets).
- ``odometry``: the odometry noise model shared by the synthetic world and the benchmark.
- ``scoring`` and ``evaluation``: consistency, pose correspondences, precision/recall/F.
- ``synthetic``: the built-in synthetic campus (embedded default data).
- ``retrieval``: PCA, binary codes, hash table, seeds.
- ``posegraph``, ``hypotheses``, ``methods`` (a registry of methods): merge, deform, preemptive re-ranking.
- ``experiment``, ``features``: the paper's benchmark experiment and image descriptors.
- ``plotting`` and ``cli``: figures and the command line on top.
"""

from deformap.config import Config
from deformap.errors import DeformapError, InputError, MapFileError
from deformap.maps import Map

__all__ = ["Config", "DeformapError", "InputError", "Map", "MapFileError", "__version__"]
__version__ = "0.1.0"
