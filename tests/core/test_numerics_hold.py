"""`numerics.hold_last`, the one sample-and-hold of the CAN-log and bag readers, against hand-worked cases."""

from __future__ import annotations

import numpy as np

from biro_core.numerics import hold_last


def test_holds_the_latest_value_until_it_is_too_old() -> None:
    t_src = np.array([0.0, 1.0, 2.0])
    v_src = np.array([10.0, 11.0, 12.0])
    t_out = np.array([-0.5, 0.0, 0.5, 1.0, 2.4, 2.6, 5.0])
    out = hold_last(t_src, v_src, t_out, max_age=0.5)
    # before the first sample: none; at a stamp: that sample; 0.6 s after the last: too old
    np.testing.assert_array_equal(out, [np.nan, 10.0, 10.0, 11.0, 12.0, np.nan, np.nan])


def test_lookahead_lets_a_frame_just_after_the_grid_point_count() -> None:
    t_src = np.array([1.005])
    v_src = np.array([7.0])
    assert np.isnan(hold_last(t_src, v_src, np.array([1.0]), max_age=1.0))[0]
    assert hold_last(t_src, v_src, np.array([1.0]), max_age=1.0, lookahead=0.01)[0] == 7.0


def test_no_source_samples_gives_nan_not_an_index_error() -> None:
    out = hold_last(np.zeros(0), np.zeros(0), np.array([0.0, 1.0]), max_age=1.0)
    assert out.shape == (2,) and np.isnan(out).all()
