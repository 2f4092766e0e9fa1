"""The loop's own smooth moves (park after homing, `move`): pneu.control.moves.SmoothMove."""

from __future__ import annotations

import numpy as np
import pytest

from pneu.control.moves import SmoothMove


def test_smooth_move_is_rest_to_rest_at_the_requested_peak_speed():
    m = SmoothMove()
    T = m.start([100.0, 200.0, 300.0], [160.0, 200.0, 270.0], peak_speed_mm_s=60.0)
    assert T == pytest.approx(1.875 * 60.0 / 60.0)
    q, qd, qdd = np.zeros(3), np.zeros(3), np.zeros(3)
    vmax = 0.0
    while m.sample(1e-3, q, qd, qdd):
        vmax = max(vmax, np.abs(qd).max())
    assert np.allclose(q, [160.0, 200.0, 270.0]) and np.allclose(qd, 0.0) and np.allclose(qdd, 0.0)
    assert vmax == pytest.approx(60.0, rel=1e-3)
