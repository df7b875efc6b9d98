"""OpenSim Storage files: exact round trip of OpenSim's own files, validation, motion columns."""

import os
from pathlib import Path

import numpy as np
import opensim as osim
import pytest

import musculax as mx
from musculax.io import read_motion, read_storage, write_motion, write_storage

MODELS = Path(__file__).parents[2] / "shared" / "models"


@pytest.fixture(scope="module")
def pendulum():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mx.io.OsimWarning)
        return mx.load_osim(MODELS / "double_pendulum.osim")


def _opensim_files(d):
    """Two files written by OpenSim itself: STOFileAdapter (.sto) and legacy Storage (.mot)."""
    rng = np.random.default_rng(0)
    t = osim.TimeSeriesTable()
    t.setColumnLabels(["q1", "q2"])
    for i in range(7):
        t.appendRow(0.01 * i, osim.RowVector(list(rng.normal(size=2) * 50)))
    t.addTableMetaDataString("inDegrees", "yes")
    sto = str(d / "osim.sto")
    osim.STOFileAdapter.write(t, sto)
    st = osim.Storage(sto)
    mot = str(d / "osim.mot")
    st.printToFile(mot, "w")
    return sto, mot


def _osim_values(path):
    t = osim.TimeSeriesTable(str(path))
    return np.array(t.getIndependentColumn()), t.getMatrix().to_numpy(), list(t.getColumnLabels())


def test_round_trip_of_opensim_files_is_exact(tmp_path):
    for src in _opensim_files(tmp_path):
        a = read_storage(src)
        assert a.labels == ["time", "q1", "q2"] and a.in_degrees and a.data.shape == (7, 3)
        t, v, labels = _osim_values(src)
        assert np.array_equal(a.time, t) and np.array_equal(a.data[:, 1:], v) and labels == ["q1", "q2"]
        out = tmp_path / ("copy" + Path(src).suffix)
        write_storage(out, a)
        b = read_storage(out)
        assert b.header == a.header and b.labels == a.labels
        assert np.array_equal(b.data, a.data)  # bit for bit
        t2, v2, _ = _osim_values(out)  # and OpenSim reads ours
        assert np.array_equal(t2, a.time) and np.array_equal(v2, a.data[:, 1:])


def test_write_is_atomic_and_leaves_no_temp_files(tmp_path, monkeypatch):
    src, _ = _opensim_files(tmp_path)
    a = read_storage(src)
    target = tmp_path / "out.sto"
    target.write_text("old")

    def boom(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        write_storage(target, a)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["osim.sto", "osim.mot", "out.sto"])


def _text(rows, labels="time\tq1\tq2", header="m\nversion=1\ninDegrees=yes"):
    return f"{header}\nendheader\n{labels}\n" + "".join("\t".join(r) + "\n" for r in rows)


def test_bad_files_are_refused(tmp_path, pendulum):
    good = [["0", "1", "2"], ["0.1", "1", "2"]]
    cases = {
        "nan.sto": (_text([["0", "1", "2"], ["0.1", "nan", "2"]]), r"row 1, column 'q1'"),
        "order.sto": (_text([["0", "1", "2"], ["0.2", "1", "2"], ["0.1", "1", "2"]]), r"not strictly increasing at row 2"),
        "same.sto": (_text([["0", "1", "2"], ["0", "1", "2"]]), r"at row 1"),
        "ragged.sto": (_text([["0", "1", "2"], ["0.1", "1"]]), r"row 1 has 2 values"),
        "text.sto": (_text([["0", "1", "x"]]), r"column 'q2': not a number"),
        "noend.sto": ("m\nversion=1\ntime\tq1\n0\t1\n", "endheader"),
    }
    for name, (text, msg) in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(mx.MotionError, match=msg):
            read_storage(p)
    p = tmp_path / "missing.mot"
    p.write_text(_text([r[:2] for r in good], labels="time\tq1"))
    with pytest.raises(mx.MotionError, match="missing coordinate column.*q2"):
        read_motion(p, pendulum)


def test_motion_degrees_and_state_labels(tmp_path, pendulum):
    times = np.linspace(0, 1, 5)
    q = np.column_stack([np.sin(times), np.cos(times)])
    write_motion(tmp_path / "a.mot", pendulum, times, q)
    st = read_storage(tmp_path / "a.mot")
    assert st.in_degrees and np.allclose(st.data[:, 1:], np.rad2deg(q), rtol=1e-15)
    t2, q2 = read_motion(tmp_path / "a.mot", pendulum)
    assert np.array_equal(t2, times) and np.allclose(q2, q, rtol=1e-15, atol=0)
    # OpenSim 4 state labels, radians
    p = tmp_path / "states.sto"
    p.write_text(_text([["0", "0.5", "-0.25"]], labels="time\t/jointset/pin2/q2/value\t/jointset/pin1/q1/value",
                       header="states\ninDegrees=no"))
    _, q3 = read_motion(p, pendulum)
    assert np.array_equal(q3, [[-0.25, 0.5]])


def test_motion_types_match_opensim():
    import warnings

    for name in ("arm26", "leg6dof9musc", "Tug_of_War", "Rajagopal2016"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", mx.io.OsimWarning)
            doc_model = mx.io.parse_osim(MODELS / f"{name}.osim")
        om = osim.Model(str(MODELS / f"{name}.osim"))
        cs = om.getCoordinateSet()
        ref = {cs.get(i).getName(): cs.get(i).getMotionType() for i in range(cs.getSize())}
        from musculax.io.osim import ModelBuilder  # build without muscles: motion types only need joints
        b = ModelBuilder(gravity=doc_model.gravity, allow_degenerate_bodies=True)
        for x in doc_model.bodies:
            b.add_body(x)
        for j in doc_model.joints:
            b.add_joint(j)
        for c in doc_model.couplers:
            b.add_coupler(c)
        model = b.build()
        types = mx.io.coordinate_motion_types(model)
        for c, t in zip(model.coordinate_names, types):
            assert (ref[c] == osim.Coordinate.Rotational) == (t == "rotational"), (name, c)
