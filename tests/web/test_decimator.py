"""The server-side decimation of the loop's 1 kHz samples for the plots (pneu.web.bridge.Decimator)."""

from __future__ import annotations

import numpy as np
import pytest

from pneu.rt.shm import TEL_COLUMN, TEL_FIELDS
from pneu.web.bridge import POINT_FIELDS, Decimator, columns

F = {name: i for i, name in enumerate(POINT_FIELDS)}


def _rows(kin, n, first_seq=0, spike_at=None):
    rows = np.zeros((n, len(TEL_FIELDS)))
    seq = np.arange(first_seq, first_seq + n)
    rows[:, TEL_COLUMN["seq"]] = seq
    rows[:, TEL_COLUMN["t_s"]] = seq * 1e-3
    rows[:, TEL_COLUMN["state"]] = 3.0  # PRINTING
    q = kin.inverse_pistons(np.array([[0.0, 0.0, -300.0]]))[0]
    for i, ax in enumerate("abc"):
        rows[:, TEL_COLUMN[f"q_ref_{ax}"]] = q[i]
        rows[:, TEL_COLUMN[f"y_{ax}"]] = q[i]
        rows[:, TEL_COLUMN[f"u_{ax}"]] = 5.0 + 0.001 * seq
    if spike_at is not None:
        rows[spike_at - first_seq, TEL_COLUMN["y_a"]] += 0.5  # one tick 0.5 mm off on piston A
    return rows


def test_fifty_points_a_second_with_the_bucket_maximum_error(kin):
    d = Decimator(kin, 1e-3, 50.0, 10.0)
    assert d.bucket_ticks == 20 and d.rate_hz == 50.0 and d.n == 500
    rows = _rows(kin, 1000, spike_at=437)  # 1 s of loop samples, one bad tick in bucket 21
    done = d.feed(rows[:333]) + d.feed(rows[333:])  # split inside a bucket: the carry completes it
    assert done == 49  # the 50th bucket waits for its last samples
    pts, cursor = d.since(0)
    assert cursor == 49 and pts.shape == (49, len(POINT_FIELDS))
    err = pts[:, F["ee_err_mm"]]
    assert err[21] > 0.1 and np.all(np.delete(err, 21) < 1e-9)  # the spike survives decimation, alone
    np.testing.assert_allclose(pts[:, F["t_s"]], (np.arange(49) * 20 + 19) * 1e-3)  # each bucket's last sample
    np.testing.assert_allclose(pts[:, F["u_a"]], 5.0 + 0.001 * (np.arange(49) * 20 + 19))
    np.testing.assert_allclose(pts[:, F["z_mm"]], -300.0, atol=1e-9)
    one = Decimator(kin, 1e-3, 50.0, 10.0)
    one.feed(rows)
    np.testing.assert_array_equal(one.since(0)[0], pts)  # the same points however the rows were split


def test_window_ring_and_json_columns(kin):
    d = Decimator(kin, 1e-3, 20.0, 10.0)
    assert d.bucket_ticks == 50 and d.n == 200
    d.feed(_rows(kin, 30_000))  # 30 s: the ring keeps the last 10 s
    pts, cursor = d.since(0)
    assert cursor == 599 and len(pts) == 200
    assert pts[-1, F["t_s"]] == pytest.approx((598 * 50 + 49) * 1e-3)  # bucket 598 ends the 599
    assert len(d.since(cursor - 3)[0]) == 3
    d.feed(_rows(kin, 100, first_seq=40_000))
    assert d.gaps == 1  # a jump in the sequence numbers (dropped samples) is counted
    nan = pts[:2].copy()
    nan[0, F["x_mm"]] = np.nan
    cols = columns(nan)
    assert cols["x_mm"][0] is None and isinstance(cols["x_mm"][1], float) and list(cols) == list(POINT_FIELDS)


def test_no_tracking_error_while_nothing_tracks(kin):
    """Homing (encoders not zeroed yet), SAFE, FAULT, ESTOP: no error value, not a huge one; a bucket with
    some tracking rows takes its maximum over those only."""
    d = Decimator(kin, 1e-3, 50.0, 10.0)
    rows = _rows(kin, 101)
    rows[:30, TEL_COLUMN["state"]] = 1.0  # HOMING, in a frame where the pistons read 400,000 mm
    rows[:30, TEL_COLUMN["y_a"]] = 4e5
    d.feed(rows)
    err = d.since(0)[0][:, F["ee_err_mm"]]
    assert np.isnan(err[0]) and err[1] < 1e-9 and np.all(err[2:] < 1e-9)  # bucket 1 straddles: tracking rows only
    assert columns(d.since(0)[0])["ee_err_mm"][0] is None
