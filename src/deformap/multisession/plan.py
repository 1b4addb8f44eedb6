"""Which pairs of sessions a merge matches, and each pair's self-contained job.

Pairs are **ordered**: every session is matched as the query against every other as the
reference, once per direction, and each session against itself (its own revisits). The paper's
methods are not symmetric: the retrieval fits its PCA and hash table on the reference and keeps
``per_query`` candidates per *query* image, the seeds and the score count query-side pairs, and
the merged map is expressed in the reference frame; so (a, b) and (b, a) see different
correspondence sets and can reach different answers. Both directions run, and a pair of sessions
is linked in the joint graph by the loops of every direction whose verdict is "match"
(docs/merge.md).

A :class:`PairJob` holds only paths, hashes and plain values (picklable, no maps), so any
``concurrent.futures`` executor or a Dask cluster can run it where the map files are readable.
Its ``key`` is a hash of both maps' content, the method and the config: a pair file on disk with
the same key is the same computation, which is what ``--resume`` relies on.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PAIRS_DIR = "pairs"
"""Sub-folder of the merge's output folder that holds one JSON file per pair."""


@dataclass(frozen=True)
class Session:
    """One session of a merge: its name, map file and content hash.

    Attributes:
        name: the map's name (unique within the merge).
        path: the map file (absolute).
        digest: SHA-256 of the file's bytes (hex).
        poses: number of poses.
    """

    name: str
    path: str
    digest: str
    poses: int


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex), read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class PairJob:
    """Everything one pair needs, as plain values.

    Attributes:
        query, reference: the two sessions (the same session for a self pair).
        method: the registered matching method's name.
        config: ``Config.to_dict()`` of the merge.
        out_file: where the pair's result JSON is written (absolute).
        key: hash of both maps' content, the method and the config.
    """

    query: Session
    reference: Session
    method: str
    config: dict[str, Any]
    out_file: str

    @property
    def is_self(self) -> bool:
        """True when the session is matched against itself (its own revisits)."""
        return self.query.name == self.reference.name

    @property
    def key(self) -> str:
        payload = json.dumps({"query": self.query.digest, "reference": self.reference.digest,
                              "method": self.method, "config": self.config}, sort_keys=True)
        return hashlib.sha256(payload.encode()).hexdigest()

    @property
    def label(self) -> str:
        """``query->reference``."""
        return f"{self.query.name}->{self.reference.name}"


def pair_file_name(query: str, reference: str) -> str:
    """``<query>__<reference>.json`` (session names are checked to be file-name safe)."""
    return f"{query}__{reference}.json"


def plan_pairs(sessions: list[Session], method: str, config: dict[str, Any], out_dir: str | Path,
               include_self: bool = True) -> list[PairJob]:
    """Every ordered pair (query, reference) of distinct sessions, then each session with itself.

    Order: by query, then reference, in the sessions' order, self pairs last (they only add
    loops inside one session, the cross pairs decide the layout). ``n`` sessions give
    ``n (n - 1)`` cross pairs plus ``n`` self pairs.
    """
    out = Path(out_dir).resolve() / PAIRS_DIR
    jobs = [PairJob(q, r, method, config, str(out / pair_file_name(q.name, r.name)))
            for q in sessions for r in sessions if q.name != r.name]
    if include_self:
        jobs += [PairJob(s, s, method, config, str(out / pair_file_name(s.name, s.name))) for s in sessions]
    return jobs
