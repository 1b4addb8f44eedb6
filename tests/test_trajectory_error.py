"""ATE after one SE(2) alignment: recovers a known transform, and sees a misplaced query."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.geometry import se2
from deformap.trajectory_error import align_se2, merged_map_error, single_map_error


@settings(max_examples=25, deadline=None)
@given(x=st.floats(-100, 100), y=st.floats(-100, 100), th=st.floats(-3.1, 3.1))
def test_alignment_recovers_a_rigid_motion(x: float, y: float, th: float) -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-50, 50, (20, 2)), np.zeros(20)])
    moved = se2.compose(np.array([x, y, th]), pts)
    t = align_se2(pts, moved)
    np.testing.assert_allclose(t[:2], [x, y], atol=1e-8)
    assert abs(float(se2.wrap_angle(t[2] - th))) < 1e-9
    assert single_map_error(pts, moved) < 1e-8


def test_merged_error_by_hand() -> None:
    # reference exact, query shifted 2 m sideways: one alignment cannot fix both
    gq = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    gr = np.column_stack([np.arange(10.0), np.full(10, 5.0), np.zeros(10)])
    frame = np.array([3.0, -1.0, 0.5])  # the reference frame seen from the world
    mq = se2.compose(se2.inverse(frame), gq + [0, 2.0, 0])
    mr = se2.compose(se2.inverse(frame), gr)
    err = merged_map_error(mq, mr, gq, gr)
    # the best rigid fit moves everything 1 m back: each pose is 1 m off
    assert err.query_m == pytest.approx(1.0) and err.reference_m == pytest.approx(1.0)
    assert err.merged_m == pytest.approx(1.0)
    exact = merged_map_error(se2.compose(se2.inverse(frame), gq), mr, gq, gr)
    assert exact.merged_m < 1e-9
    np.testing.assert_allclose(exact.alignment, frame, atol=1e-9)
