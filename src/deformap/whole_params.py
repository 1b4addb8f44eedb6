"""Parameters of matching whole sessions (issue 23): seeds along the whole query, the loops' heading
check, and the verdict. One frozen dataclass, composed into :class:`deformap.config.Config` as its
field ``whole_session``; it imports only the errors from the package so that the config can hold it.

Used by :mod:`deformap.methods.robust.seeds` (seeds), :mod:`deformap.methods.robust.method` (the heading
check of its loop gate) and :mod:`deformap.methods.robust.verdict` (the verdict); docs/verdict.md.
Distances in metres, angles in radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from deformap.errors import ConfigError


class WholeSessionParamsError(ConfigError):
    """A bad value of a whole-session parameter (a config error naming the field)."""


@dataclass(frozen=True)
class WholeSessionParams:
    """Seeds, loop heading and verdict parameters of whole-session matching (docs/verdict.md)."""

    seed_stretch_m: float = 50.0
    """Seeds come from along the whole query: its travel is cut into stretches of this length and
    each stretch offers its best-supported pair of C as a seed candidate. 50 m is half the 100 m
    of street that makes two sessions "share a street" (SPEC section 11), so every shared street
    holds at least one whole stretch."""
    seed_window_m: float = 50.0
    """A seed candidate's support is counted over the query poses within this travel distance of
    its query pose (either side): those with a pair of C within D of each other under the seed's
    rigid alignment. Over 50 m the dead-reckoned poses' drift stays well within D."""
    max_loop_heading_rad: float | None = None
    """A loop (an identity constraint: "the same pose") whose two poses face directions differing by
    more than this in the solved map is dropped by robust's gate, not grown along a street and not
    counted by the verdict: the loop heading sigma (0.5 rad) lets the chi-square gate pass poses at a
    crossing facing 90 degrees apart (docs/merge.md, "The heading gate"). None (the default): from
    both maps' odometry, :func:`deformap.methods.robust.verdict.loop_heading_tolerance` (the heading
    noise both accumulate over D of travel, at the gate's chi-square bound: 0.15 rad for odometry
    of 0.01 rad per metre at 1 m steps, the value first chosen by measurement; 0.37 rad for the
    Nordland maps' 6 m steps). A number fixes it for every pair."""
    min_overlap_m: float = 100.0
    """A "match" needs the best hypothesis's loops from C to cover an unbroken stretch of at least
    this many metres of travel in both sessions: the street length that makes two sessions share
    a street (SPEC section 11)."""
    bin_loops: int = 3
    """Loops from C a travel bin of D (``match_radius_m``) must hold to count towards the stretch."""
    max_gap_m: float = 20.0
    """Longest run of travel without supported bins that a stretch may bridge (m)."""

    def __post_init__(self) -> None:
        for name in ("seed_stretch_m", "seed_window_m", "max_loop_heading_rad", "min_overlap_m"):
            value = getattr(self, name)
            if name == "max_loop_heading_rad" and value is None:
                continue  # from the maps' odometry
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise WholeSessionParamsError(f"whole_session.{name}: must be a positive number"
                                              f"{' or null' if name == 'max_loop_heading_rad' else ''}, got {value!r}")
        if isinstance(self.bin_loops, bool) or not isinstance(self.bin_loops, int) or self.bin_loops < 1:
            raise WholeSessionParamsError(f"whole_session.bin_loops: must be a positive integer, got {self.bin_loops!r}")
        gap = self.max_gap_m
        if isinstance(gap, bool) or not isinstance(gap, (int, float)) or not math.isfinite(gap) or gap < 0:
            raise WholeSessionParamsError(f"whole_session.max_gap_m: must be a non-negative number, got {gap!r}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: Any) -> WholeSessionParams:
        """From :meth:`to_dict` output; unknown keys raise :class:`WholeSessionParamsError`."""
        if isinstance(values, cls):
            return values
        if not isinstance(values, dict):
            raise WholeSessionParamsError(f"whole_session: expected an object of parameters, got {values!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise WholeSessionParamsError(f"whole_session: unknown field(s) {', '.join(unknown)}")
        return cls(**values)
