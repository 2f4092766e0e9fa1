"""Points CSV with staggered layers (issue 13 item 4): one pitch, each layer on its own grid origin.

The layers of the issue's example: z = -300 on x = -75, -65, ..., -25 and z = -290 on x = -60, -50, ..., -20
(10 mm pitch, both on y = -60 ... -20). The plan must print exactly those points, print steps stay 10 mm
grid steps within each layer, and the layer change travels straight up and then to the nearest point of
the next layer, measured in mm.
"""

import numpy as np
import pytest

from pneu import job as jobmod
from pneu.errors import InputError
from pneu.planning import inputs, points_csv, validate

Y_MM = np.arange(-60.0, -19.0, 10.0)


def _write(path, layers):
    rows = ["x,y,z"]
    for z, xs in layers:
        rows += [f"{x:g},{y:g},{z:g}" for x in xs for y in Y_MM]
    path.write_text("\n".join(rows) + "\n")
    return path


def _layer_pts(z, xs):
    return np.array([[x, y, z] for x in xs for y in Y_MM])


def _printed(layer):
    pts = [s.points for s in layer.segments if s.kind == "print"]
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _as_set(a):
    return {tuple(np.round(p, 9)) for p in np.asarray(a)}


LOW_XS = np.arange(-75.0, -24.0, 10.0)     # -75 ... -25
HIGH_XS = np.arange(-60.0, -19.0, 10.0)    # -60 ... -20: offset 15 mm = 1.5 cells


def test_each_layer_keeps_its_own_origin(tmp_path):
    obj = points_csv.load(_write(tmp_path / "s.csv", [(-300, LOW_XS), (-290, HIGH_XS)]))
    assert obj.cell_mm == 10.0
    assert [l.origin_mm for l in obj.layers] == [(-75.0, -60.0), (-60.0, -60.0)]
    assert _as_set(obj.layer_points_mm(0)) == _as_set(_layer_pts(-300, LOW_XS))
    assert _as_set(obj.layer_points_mm(1)) == _as_set(_layer_pts(-290, HIGH_XS))


@pytest.mark.parametrize("optimizer", ["best", "thesis"])
def test_staggered_layers_plan_every_point_and_change_layer_to_the_nearest_point(tmp_path, cfg, kin, optimizer):
    path = _write(tmp_path / "staggered.csv", [(-300, LOW_XS), (-290, HIGH_XS)])
    job, n = inputs.plan_input(str(path), cfg, kin, optimizer=optimizer)
    assert n == 2 * 6 * 5 - 5  # 30 + 25 points
    low, high = job.layers
    assert (low.z, high.z) == (-300.0, -290.0)
    # coverage, exactly: each layer prints its own points once and nothing else
    for layer, want in ((low, _layer_pts(-300, LOW_XS)), (high, _layer_pts(-290, HIGH_XS))):
        got = _printed(layer)
        joints = sum(1 for a, b in zip(layer.segments, layer.segments[1:]) if a.kind == b.kind == "print")
        assert len(got) - joints == len(want)
        assert _as_set(got) == _as_set(want)
        for s in layer.segments:
            if s.kind == "print" and len(s.points) > 1:
                step = np.abs(np.diff(s.points[:, :2], axis=0)).sum(axis=1)
                assert np.allclose(step, 10.0)
    validate.check_plan(job, [_layer_pts(-300, LOW_XS), _layer_pts(-290, HIGH_XS)])
    back = jobmod.from_dict(job.to_dict())  # what `pneuctl print job.json` reads: the job format's own rules
    assert [len(l.segments) for l in back.layers] == [len(l.segments) for l in job.layers]
    end = low.segments[-1].points[-1]
    up, pre = high.segments[0], high.segments[1]
    assert up.kind == pre.kind == "travel"
    np.testing.assert_allclose(up.points, [end, [end[0], end[1], -290.0]])
    start = pre.points[-1]
    d_mm = np.hypot(*(_layer_pts(-290, HIGH_XS)[:, :2] - end[:2]).T)
    # every column of the first layer but x = -75 lies half a cell (5 mm) from two columns of the second
    # one, on the same row; x = -75 lies 15 mm from x = -60
    assert end[0] in LOW_XS and end[1] in Y_MM
    assert d_mm.min() == pytest.approx(15.0 if end[0] == -75.0 else 5.0)
    assert start[1] == end[1] and abs(start[0] - end[0]) == pytest.approx(d_mm.min())
    assert np.hypot(*(start[:2] - end[:2])) == pytest.approx(d_mm.min(), abs=1e-9)
    assert pre.length_mm == pytest.approx(d_mm.min(), abs=1e-9)
    assert high.segments[2].kind == "print" and np.allclose(high.segments[2].points[0], start)


def test_layer_change_goes_to_the_unique_nearest_point(tmp_path, cfg, kin):
    """Layer 2 offset by 3 mm (x = -63 ... -23): from the end of layer 1 one point is nearest."""
    high = np.arange(-63.0, -22.0, 10.0)
    path = _write(tmp_path / "offset3.csv", [(-300, LOW_XS), (-290, high)])
    job, _ = inputs.plan_input(str(path), cfg, kin)
    end = job.layers[0].segments[-1].points[-1]
    pre = job.layers[1].segments[1]
    pts = _layer_pts(-290, high)
    d_mm = np.hypot(*(pts[:, :2] - end[:2]).T)
    assert (d_mm == d_mm.min()).sum() == 1
    np.testing.assert_allclose(pre.points[-1], pts[int(np.argmin(d_mm))])
    # from x = -25 the nearest is x = -23 on the same row (2 mm); from x = -75 it is x = -63 (12 mm)
    assert pre.length_mm == pytest.approx(2.0 if end[0] == -25.0 else 12.0)


def test_a_point_off_its_own_layers_grid_is_refused_naming_line_and_layer(tmp_path):
    path = _write(tmp_path / "bad.csv", [(-300, LOW_XS), (-290, HIGH_XS)])
    lines = path.read_text().splitlines()
    lines.append("-57,-60,-290")  # 3 mm off layer -290's grid through x = -60
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as exc:
        points_csv.load(path, cell_mm=10.0)
    msg = str(exc.value)
    assert f"line {len(lines)}:" in msg and "(-57, -60, -290)" in msg and "layer z -290" in msg
    assert "through (-60, -60)" in msg
