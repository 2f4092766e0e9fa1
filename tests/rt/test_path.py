"""The path the loop follows: pneu.rt.kernels.sample_path (the interpolation every tick runs), the path
streamer and the approach in front of a path (pneu.rt.path)."""

from __future__ import annotations

import numpy as np
import pytest

from pneu.control.trajectory import hold, move_to
from pneu.rt import shm
from pneu.rt.kernels import sample_path
from pneu.rt.path import UNKNOWN_TOTAL, PathStreamer, Pieces, with_approach


def _ring():
    """A 4-row path ring; rows 3 and 0 hold the numbers the tests interpolate between (a wrap)."""
    ring = np.zeros((4, len(shm.TRAJ_FIELDS)))
    ring[3, 0:9] = [4, 8, 12, 10, -20, 30, 100, 0, -100]   # q, q', q'' of path sample 3
    ring[0, 0:9] = [8, 0, 12, 30, -20, 10, -100, 0, 100]   # of path sample 4 (ring slot 0)
    ring[3, 9:12] = [1, 2, 5]                              # extrude, layer, segment of sample 3
    return ring


def _sample(ring, k, k1, f, rate, rate_dot):
    q, qd, qdd = np.zeros(3), np.zeros(3), np.zeros(3)
    slot = sample_path(ring, k, k1, f, rate, rate_dot, q, qd, qdd)
    return slot, q, qd, qdd


def test_sample_path_at_half_rate_with_a_changing_rate_across_the_wrap():
    # s = 3.25: q = q3 + 0.25 (q4 - q3); q' and q'' likewise, then q' r and q'' r^2 + q' r'
    slot, q, qd, qdd = _sample(_ring(), 3, 4, 0.25, 0.5, 2.0)
    assert slot == 3  # the tags of sample 3 apply until sample 4 is reached
    assert q.tolist() == [5.0, 6.0, 12.0]
    assert qd.tolist() == [7.5, -10.0, 12.5]                # (15, -20, 25) * 0.5
    assert qdd.tolist() == [42.5, -40.0, 37.5]              # (50, 0, -50) * 0.25 + (15, -20, 25) * 2


def test_sample_path_paused_and_faster_than_nominal():
    # r = 0 with r' = -1.5 (the end of a pause ramp): standing still, decelerating along q'
    _, q, qd, qdd = _sample(_ring(), 3, 4, 0.5, 0.0, -1.5)
    assert q.tolist() == [6.0, 4.0, 12.0] and qd.tolist() == [0.0, 0.0, 0.0]
    assert qdd.tolist() == [-30.0, 30.0, -30.0]             # (20, -20, 20) * -1.5
    # r = 1.5 steady, exactly on sample 3
    _, q, qd, qdd = _sample(_ring(), 3, 4, 0.0, 1.5, 0.0)
    assert q.tolist() == [4.0, 8.0, 12.0]
    assert qd.tolist() == [15.0, -30.0, 45.0] and qdd.tolist() == [225.0, 0.0, -225.0]


def test_sample_path_on_the_last_sample_holds_it():
    ring = _ring()
    _, q, qd, _ = _sample(ring, 3, 3, 0.0, 1.0, 0.0)  # the loop passes k1 = k at the path's end
    assert q.tolist() == [4.0, 8.0, 12.0] and qd.tolist() == [10.0, -20.0, 30.0]


def _pieces(cfg, kin, n_hold=3000):
    q0 = np.array([240.0, 250.0, 260.0])
    approach = move_to(q0 - 20.0, q0, cfg, kin)
    path = hold(q0, n_hold, cfg, kin)
    path.layer[:] = 0
    path.extrude[1000:] = True
    return approach, path


def test_streamer_writes_pieces_back_to_back_and_never_over_the_samples_in_use(cfg, kin):
    approach, path = _pieces(cfg, kin)
    sh = shm.Shared(16, 1024)
    stream = PathStreamer(sh, Pieces([approach, path], layer_offset=2), traj_id=7)
    total = approach.n + path.n
    assert (sh.ctl[shm.CTL_TRAJ_TOTAL], sh.ctl[shm.CTL_TRAJ_ID]) == (UNKNOWN_TOTAL, 7)  # not known yet
    stream.feed(0)
    assert stream.written == sh.ctl[shm.CTL_TRAJ_WRITTEN] == 1024 - 4  # 4 rows kept behind the reader
    read = 0
    rows = np.zeros((total, len(shm.TRAJ_FIELDS)))
    while read < total - 1:
        hi = int(sh.ctl[shm.CTL_TRAJ_WRITTEN])
        for k in range(read, hi):
            rows[k] = sh.traj[k % sh.traj_n]
        read = hi - 1
        stream.feed(read)
        assert stream.written - read <= 1024 - 4
    assert stream.done and stream.written == total and sh.ctl[shm.CTL_TRAJ_TOTAL] == total
    assert np.array_equal(rows[:approach.n, 0:3], approach.q_mm)
    assert np.array_equal(rows[approach.n:, 0:3], path.q_mm)
    assert (rows[:approach.n, 10] == -1).all() and (rows[approach.n:, 10] == 2).all()  # job layers shifted
    assert rows[approach.n + 999, 9] == 0.0 and rows[approach.n + 1000, 9] == 1.0


def test_streamer_tops_up_only_below_half_a_ring(cfg, kin):
    _, path = _pieces(cfg, kin)
    sh = shm.Shared(16, 1024)
    stream = PathStreamer(sh, Pieces([path]), traj_id=1)
    stream.feed(0)
    assert not stream.needs_feed(500)        # 1020 written, 520 ahead of the reader
    assert stream.needs_feed(509)            # 511 ahead: less than half of 1024


def test_approach_only_when_the_path_starts_elsewhere(cfg, kin):
    _, path = _pieces(cfg, kin)
    assert with_approach(path.q_mm[0] + 0.5e-3, path, cfg, kin) == [path]
    pieces = with_approach(path.q_mm[0] + np.array([0.0, 4.0, 0.0]), path, cfg, kin)
    assert len(pieces) == 2 and pieces[1] is path
    assert pieces[0].q_mm[0] == pytest.approx(path.q_mm[0] + [0.0, 4.0, 0.0])
    assert np.abs(pieces[0].q_mm[-1] - path.q_mm[0]).max() < 1e-9 and (pieces[0].layer == -1).all()
