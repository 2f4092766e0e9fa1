import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pneu.kinematics import DeltaKinematics, Unreachable


def test_default_matches_config(kin):
    k = DeltaKinematics.default()
    p = np.array([[10.0, -20.0, -300.0], [0.0, 0.0, -500.0]])
    assert np.array_equal(k.inverse(p), kin.inverse(p))


def test_thesis_geometry_vectors():
    k = DeltaKinematics.default()
    assert np.allclose(k.a[0], [734.0, 0, 0])
    assert np.allclose(np.linalg.norm(k.b, axis=1), 61.0)
    assert np.allclose(np.degrees(np.arctan2(k.b[:, 1], k.b[:, 0])) % 360, [15.68, 135.68, 255.68])
    assert np.allclose(np.linalg.norm(k.d0, axis=1), 1.0)
    assert np.allclose(np.degrees(np.arcsin(-k.d0[:, 2])), 38.0)


def test_centre_axis_values():
    # Along the central axis all three actuators are equal; d = 0 puts the platform ~317 mm below O
    # (PLANT.md 3.1 table, alpha from horizontal) and the stroke end d = 250 at ~726 mm.
    k = DeltaKinematics.default()
    p0 = k.forward([0.0, 0.0, 0.0])
    assert abs(p0[0]) < 1e-9 and abs(p0[1]) < 1e-9 and p0[2] == pytest.approx(-316.63, abs=0.01)
    assert k.forward([250.0] * 3)[2] == pytest.approx(-726.20, abs=0.01)
    d = k.inverse([0.0, 0.0, -300.0])
    assert np.ptp(d) < 1e-9 and d[0] == pytest.approx(-7.1175, abs=1e-3)


def test_each_rod_has_length_l(kin):
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(-100, 100, 500), rng.uniform(-100, 100, 500), rng.uniform(-600, -250, 500)])
    p = p[kin.reachable(p)]
    s = kin.rod_vectors(p)
    assert np.abs(np.linalg.norm(s, axis=2) - 746.0).max() < 1e-9


def _workspace_points(kin, n, seed):
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(-400, 400, n), rng.uniform(-400, 400, n), rng.uniform(-800, 0, n)])
    return p[kin.reachable(p)]


def test_round_trip_over_workspace_vectorized(kin):
    p = _workspace_points(kin, 400_000, 2)
    assert len(p) > 50_000
    err = np.abs(kin.forward(kin.inverse(p)) - p).max()
    assert err <= 1e-9


@settings(max_examples=3000, deadline=None)
@given(st.floats(-400, 400), st.floats(-400, 400), st.floats(-800, 0))
def test_round_trip_property(kin, x, y, z):
    p = np.array([x, y, z])
    if not kin.reachable(p):
        with pytest.raises(Unreachable):
            kin.inverse(p)
        return
    back = kin.forward(kin.inverse(p))
    assert np.abs(back - p).max() <= 1e-9


def test_forward_round_trip_in_joint_space(kin):
    rng = np.random.default_rng(3)
    d = rng.uniform(-250, 250, (200_000, 3))
    p = kin.forward(d, check=False)
    ok = kin.reachable(p)
    assert ok.sum() > 10_000
    assert np.abs(kin.inverse(p[ok]) - d[ok]).max() <= 1e-9


def test_unreachable_names_first_index_and_coordinates(kin):
    pts = np.array([[0, 0, -300.0], [0, 0, -310.0], [0, 0, -2000.0], [900, 0, -300.0]])
    with pytest.raises(Unreachable) as e:
        kin.inverse(pts)
    assert e.value.index == 2 and e.value.coords == (0.0, 0.0, -2000.0)
    assert "point 2" in str(e.value) and "-2000.0000" in str(e.value)
    assert isinstance(e.value, ValueError)


def test_unreachable_reasons(kin):
    with pytest.raises(Unreachable, match="stroke exceeded"):
        kin.inverse([0, 0, -800.0])  # needs d > 250
    with pytest.raises(Unreachable, match="no real solution"):
        kin.inverse([0, 0, -3000.0])
    with pytest.raises(Unreachable, match="not finite"):
        kin.inverse([np.nan, 0, -300.0])
    with pytest.raises(Unreachable, match="outside the stroke"):
        kin.forward([0, 0, 300.0])
    with pytest.raises(Unreachable, match="no assembly"):
        kin.forward([-250.0, -250.0, -250.0])  # all sliders at the upper end: rods cannot meet


def test_no_nan_is_ever_returned_for_reachable(kin):
    p = _workspace_points(kin, 50_000, 4)
    assert np.isfinite(kin.inverse(p)).all() and np.isfinite(kin.forward(kin.inverse(p))).all()


def test_single_point_and_batch_agree(kin):
    p = np.array([12.0, -7.0, -320.0])
    assert kin.inverse(p).shape == (3,)
    assert np.allclose(kin.inverse(p), kin.inverse(p[None])[0], atol=0, rtol=0)
    assert kin.forward(kin.inverse(p)).shape == (3,)


def test_jacobian_matches_finite_differences(kin):
    p = np.array([30.0, -20.0, -350.0])
    jac = kin.jacobian(p)
    h = 1e-4
    fd = np.column_stack([(kin.inverse(p + h * e) - kin.inverse(p - h * e)) / (2 * h) for e in np.eye(3)])
    assert np.abs(jac - fd).max() < 1e-7


def test_jacobian_dot_matches_finite_differences(kin):
    p = np.array([30.0, -20.0, -350.0])
    v = np.array([50.0, 20.0, -10.0])
    h = 1e-5
    fd = (kin.jacobian(p + h * v) - kin.jacobian(p - h * v)) / (2 * h)
    assert np.abs(kin.jacobian_dot(p, v) - fd).max() < 1e-7


def test_velocity_maps_are_inverse(kin):
    p = np.array([[10.0, 5.0, -300.0], [-40.0, 60.0, -450.0]])
    v = np.array([[100.0, 0.0, 0.0], [0.0, -30.0, 20.0]])
    q = kin.joint_velocity(p, v)
    assert np.allclose(kin.task_velocity(p, q), v, atol=1e-9)


def test_piston_mapping(kin):
    assert kin.piston_from_d(-250.0) == 0.0 and kin.piston_from_d(250.0) == 500.0
    assert kin.d_from_piston(kin.piston_from_d(12.5)) == 12.5


def test_workspace_range_on_axis(kin):
    lo, hi = kin.workspace_z_range()
    assert lo == pytest.approx(-726.0, abs=1.0)
    assert -300.0 > lo and -240.0 < hi  # the thesis layers are inside


def test_verify_tool_reports_small_error():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pneu.cli.main", "verify-kinematics"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "sample:circle" in r.stdout and "sample:sphere" in r.stdout
    worst = float(r.stdout.strip().splitlines()[-1].split()[3])
    assert worst <= 1e-9
