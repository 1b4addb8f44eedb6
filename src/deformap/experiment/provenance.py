"""Which map content each benchmark task was built from, so that resume is keyed on content.

The builder records in every manifest task the SHA-256 of its query and reference maps
(``query_sha256``, ``reference_sha256``; :func:`deformap.fingerprint.map_content_hash`). A task
result echoes its task record, so a result is kept on ``--resume`` only while the manifest's
record, hashes included, is unchanged: rebuilding into the same folder with another seed changes
the maps, their hashes and so every task's record, and every task is recomputed. The runner also
checks each map it loads against the recorded hash (:func:`check_task_maps`), so a map file
replaced after the build is named instead of silently judged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from deformap.errors import InputError
from deformap.fingerprint import map_content_hash
from deformap.maps import Map

ROLES = ("query", "reference")


def record_map_hashes(bench_dir: str | Path, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Add ``<role>_sha256`` to each task record that lacks it (each distinct map file is read and
    hashed once; a hash the builder took from the map it wrote is kept)."""
    from deformap.io.map import read_map

    cache: dict[str, str] = {}
    for record in records:
        for role in ROLES:
            if f"{role}_sha256" in record:
                continue
            rel = str(record[role])
            if rel not in cache:
                cache[rel] = map_content_hash(read_map(Path(bench_dir) / rel))
            record[f"{role}_sha256"] = cache[rel]
    return records


def check_task_maps(bench_dir: str | Path, task: dict[str, Any], query: Map, reference: Map) -> None:
    """Raise :class:`InputError` naming the map file when a loaded map's content differs from the
    hash the manifest recorded for it (a manifest without hashes is not checked)."""
    for role, m in zip(ROLES, (query, reference)):
        recorded = task.get(f"{role}_sha256")
        if isinstance(recorded, str) and recorded != map_content_hash(m):
            raise InputError(f"{Path(bench_dir) / task[role]}: content differs from the manifest's record for task "
                             f"{task['id']} (field '{role}_sha256'): the map changed after the build; rebuild the "
                             "benchmark with --build")
