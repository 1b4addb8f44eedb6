"""Corrupted and random inputs for the file readers, shared by the property tests and
``benchmarks/fuzz.py``.

Four readers take user files: maps (:func:`deformap.io.map.read_map`), match outputs
(:func:`deformap.io.match.read_match`), descriptor files (:func:`deformap.io.descriptors.read_descriptors`)
and configs (:func:`deformap.cli.common.load_config`). Each must either return its value or raise an
:class:`~deformap.errors.InputError` (the CLI's exit 2). Anything else — another exception, or a
``DeformapError`` that is not bad input (exit 1) — is a *crash*. :func:`judge` says which.

Inputs come from two generators, both driven by a ``numpy`` random generator so every run is
reproducible from its seed: :func:`mutate` corrupts the bytes of a valid file (bit flips, cuts,
insertions, zeroed or duplicated spans), :func:`random_fields` writes a structurally valid file
whose fields hold random values (wrong dtypes and shapes, NaN and infinity, strings, nesting).
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from deformap.errors import DeformapError, InputError

KINDS = ("map", "match", "descriptors", "config")
"""The readers under test."""


def reader(kind: str) -> Callable[[Path], Any]:
    """The reader function of ``kind`` (one of :data:`KINDS`)."""
    if kind == "map":
        from deformap.io.map import read_map

        return read_map
    if kind == "match":
        from deformap.io.match import read_match

        return read_match
    if kind == "descriptors":
        from deformap.io.descriptors import read_descriptors

        return read_descriptors
    if kind == "config":
        from deformap.cli.common import load_config

        return load_config
    raise ValueError(f"unknown reader kind {kind!r}")


def judge(kind: str, path: Path) -> str | None:
    """Read ``path`` with the reader of ``kind``: ``None`` when it returned or raised bad input,
    else a one-line description of the crash."""
    try:
        reader(kind)(path)
    except InputError:
        return None
    except DeformapError as exc:
        return f"internal DeformapError (exit 1): {type(exc).__name__}: {exc}"
    except RecursionError as exc:
        return f"RecursionError: {exc}"
    except Exception as exc:  # noqa: BLE001 - the point is to catch every kind
        return f"{type(exc).__name__}: {exc}"
    return None


# --- valid examples -----------------------------------------------------------------------------

def valid_examples(folder: Path) -> dict[str, bytes]:
    """One small valid file of each kind (bytes), written through the project's own writers."""
    from deformap import methods
    from deformap.config import Config
    from deformap.io.descriptors import DescriptorSet, write_descriptors
    from deformap.io.map import write_map
    from deformap.io.match import match_payload
    from deformap.atomic import write_json
    from deformap.testing.correspondences import brute_force
    from deformap.testing.roads import road_pair

    folder.mkdir(parents=True, exist_ok=True)
    rp = road_pair(40.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=3, descriptor_dim=8)
    write_map(folder / "map.npz", rp.query)
    config = Config().replace(seeds=2, keep=1, iterations=1)
    ranked = methods.get_method("multiple").function(rp.query, rp.reference, brute_force(rp.query, rp.reference), config)
    write_json(folder / "match.json", match_payload(ranked, config, keep_poses=2))
    names = tuple(f"img{i:03d}.png" for i in range(len(rp.query)))
    write_descriptors(folder / "descriptors.npz", DescriptorSet(rp.query.descriptors, names, {"kind": "test"}))
    (folder / "config.json").write_text(json.dumps(Config().replace(seeds=3, match_radius_m=8.0).to_dict()))
    return {kind: (folder / f"{kind}{'.json' if kind in ('match', 'config') else '.npz'}").read_bytes()
            for kind in KINDS}


# --- corrupted bytes ----------------------------------------------------------------------------

def mutate(data: bytes, rng: np.random.Generator) -> bytes:
    """A corrupted copy of ``data``: one to three random byte-level edits."""
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        n = len(out)
        op = int(rng.integers(0, 7))
        if n == 0:
            out += rng.bytes(int(rng.integers(1, 64)))
            continue
        i = int(rng.integers(0, n))
        if op == 0:  # flip bits
            for j in rng.integers(0, n, size=int(rng.integers(1, 9))):
                out[int(j)] ^= 1 << int(rng.integers(0, 8))
        elif op == 1:  # cut short
            del out[i:]
        elif op == 2:  # insert random bytes
            out[i:i] = rng.bytes(int(rng.integers(1, 65)))
        elif op == 3:  # zero a span
            k = int(rng.integers(1, 65))
            out[i:i + k] = bytes(len(out[i:i + k]))
        elif op == 4:  # duplicate a span
            k = int(rng.integers(1, 257))
            out[i:i] = out[i:i + k]
        elif op == 5:  # delete a span
            del out[i:i + int(rng.integers(1, 65))]
        else:  # overwrite with printable noise (hits JSON syntax and numbers)
            k = int(rng.integers(1, 17))
            noise = rng.choice(list(b'0123456789-+.eE[]{}":,nulltrueInfinityNaN '), size=k).astype(np.uint8).tobytes()
            out[i:i + k] = noise
    return bytes(out)


# --- random field values ------------------------------------------------------------------------

_SPECIAL = (0.0, -0.0, 1e308, -1e308, float("inf"), float("-inf"), float("nan"), 5e-324)


def random_json_value(rng: np.random.Generator, depth: int = 0) -> Any:
    """A random JSON value (NaN and infinity included, as Python's json writes them)."""
    choice = int(rng.integers(0, 10 if depth < 3 else 7))
    if choice == 0:
        return None
    if choice == 1:
        return bool(rng.integers(0, 2))
    if choice == 2:
        return int(rng.integers(-2**62, 2**62)) if rng.random() < 0.3 else int(rng.integers(-3, 20))
    if choice == 3:
        return float(rng.choice(_SPECIAL)) if rng.random() < 0.4 else float(rng.normal() * 10 ** rng.integers(0, 6))
    if choice == 4:
        return "".join(chr(int(c)) for c in rng.integers(32, 0x2FF, size=int(rng.integers(0, 12))))
    if choice == 5:
        return 10 ** int(rng.integers(18, 400))  # integers beyond int64
    if choice == 6:
        return str(rng.choice(["multiple", "naive", "paper", "exact", "", "gauss-newton", "1", "query"]))
    if choice in (7, 8):
        return [random_json_value(rng, depth + 1) for _ in range(int(rng.integers(0, 5)))]
    return {str(rng.choice(["rank", "score", "query", "reference", "correspondences", "x", "merged_poses"])):
            random_json_value(rng, depth + 1) for _ in range(int(rng.integers(0, 4)))}


def _random_array(rng: np.random.Generator) -> np.ndarray:
    shape = tuple(int(s) for s in rng.integers(0, 6, size=int(rng.integers(0, 4))))
    kind = int(rng.integers(0, 7))
    if kind == 0:
        return rng.normal(size=shape)
    if kind == 1:
        a = rng.normal(size=shape).astype(np.float32)
        if a.size:
            a.flat[int(rng.integers(0, a.size))] = rng.choice(_SPECIAL)
        return a
    if kind == 2:
        return rng.integers(-5, 5, size=shape)
    if kind == 3:
        return np.array(rng.choice(["deformap-map", "deformap-descriptors", "x", "{}", "[]", "1"]))
    if kind == 4:
        return rng.integers(0, 2, size=shape).astype(bool)
    if kind == 5:
        return np.zeros(shape, dtype=np.complex64)
    return np.array(int(rng.integers(-2, 4)))


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, mode="w") as archive:
        for key, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)
            archive.writestr(f"{key}.npy", member.getvalue())
    return buffer.getvalue()


def _npz_arrays(data: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        return {k: archive[k] for k in archive.files}


def random_fields(kind: str, valid: bytes, rng: np.random.Generator) -> bytes:
    """A file of ``kind`` that parses as its container (zip of arrays, JSON) but holds random values
    in one to three of its fields (or lacks them, or has extra ones)."""
    if kind in ("map", "descriptors"):
        arrays = _npz_arrays(valid)
        keys = sorted(arrays)
        for _ in range(int(rng.integers(1, 4))):
            key = str(rng.choice(keys))
            roll = rng.random()
            if roll < 0.15:
                arrays.pop(key, None)
            elif roll < 0.3 and key in arrays and arrays[key].size:  # a valid array with one bad value
                a = arrays[key].copy()
                if a.dtype.kind == "f":
                    a.flat[int(rng.integers(0, a.size))] = rng.choice(_SPECIAL)
                    arrays[key] = a
                else:
                    arrays[key] = _random_array(rng)
            elif roll < 0.4 and key in arrays:  # the right values in the wrong shape
                arrays[key] = arrays[key].reshape(-1)[: max(arrays[key].size - 1, 0)]
            else:
                arrays[key] = _random_array(rng)
        if rng.random() < 0.1:
            arrays[f"extra_{int(rng.integers(0, 9))}"] = _random_array(rng)
        return _npz_bytes(arrays)
    payload = json.loads(valid)
    for _ in range(int(rng.integers(1, 4))):
        target = payload
        if kind == "match" and payload.get("hypotheses") and isinstance(payload["hypotheses"], list) \
                and rng.random() < 0.6:
            target = payload["hypotheses"][int(rng.integers(0, len(payload["hypotheses"])))]
            if not isinstance(target, dict):
                continue
            if "merged_poses" in target and isinstance(target["merged_poses"], dict) and rng.random() < 0.3:
                target = target["merged_poses"]
        if not isinstance(target, dict) or not target:
            continue
        key = str(rng.choice(sorted(target)))
        roll = rng.random()
        if roll < 0.15:
            target.pop(key)
        elif roll < 0.3 and isinstance(target[key], list) and target[key]:
            lst = list(target[key])
            lst[int(rng.integers(0, len(lst)))] = random_json_value(rng)
            target[key] = lst
        else:
            target[key] = random_json_value(rng)
    if rng.random() < 0.05:
        payload = random_json_value(rng)
    return json.dumps(payload).encode()
