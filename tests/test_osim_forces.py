"""The loader and the forces it cannot model: ``::`` element names, the one warning, refusal on request.

The contact model is written by OpenSim 4.6 itself (double_pendulum plus a HuntCrossleyForce,
whose ContactParametersSet OpenSim names ``HuntCrossleyForce::ContactParametersSet``, a
BushingForce and a Millard2012AccelerationMuscle); the other forces are hand-written snippets.
"""

import re
import warnings
from pathlib import Path

import opensim as osim
import pytest

import musculax as mx
from musculax.io.osim import _Doc

MODELS = Path(__file__).parents[2] / "shared" / "models"
PENDULUM = (MODELS / "double_pendulum.osim").read_text()


@pytest.fixture(scope="module")
def contact(tmp_path_factory):
    m = osim.Model(str(MODELS / "double_pendulum.osim"))
    ground, rod2 = m.getGround(), m.getBodySet().get("rod2")
    m.addContactGeometry(osim.ContactHalfSpace(osim.Vec3(0, -2, 0), osim.Vec3(0, 0, -1.5707963), ground, "floor"))
    m.addContactGeometry(osim.ContactSphere(0.05, osim.Vec3(0, -1, 0), rod2, "tip"))
    hc = osim.HuntCrossleyForce()
    hc.setName("tip_contact")
    hc.addGeometry("floor")
    hc.addGeometry("tip")
    m.addForce(hc)
    m.addForce(osim.BushingForce("bush", ground, rod2))
    mu = osim.Millard2012AccelerationMuscle("accel_mus", 100.0, 0.1, 0.1, 0.0)
    mu.addNewPathPoint("o", ground, osim.Vec3(0.1, 0, 0))
    mu.addNewPathPoint("i", rod2, osim.Vec3(0.1, -0.5, 0))
    m.addForce(mu)
    m.finalizeConnections()
    path = tmp_path_factory.mktemp("contact") / "contact.osim"
    m.printToXML(str(path))
    return path


def _load_recording(path, **kw):
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        model = mx.load_osim(path, **kw)
    return model, [w for w in rec if issubclass(w.category, mx.io.OsimWarning)]


def _line(text, needle):
    return text[:text.index(needle)].count("\n") + 1


def test_colon_names_are_read_as_written(contact):
    text = contact.read_text()
    assert "<HuntCrossleyForce::ContactParametersSet" in text  # what OpenSim writes
    doc = _Doc(contact)
    tags = {el.tag for el in doc.root.iter()}
    assert {"HuntCrossleyForce::ContactParametersSet", "HuntCrossleyForce::ContactParameters"} <= tags
    el = next(e for e in doc.root.iter() if e.tag == "HuntCrossleyForce::ContactParameters")
    assert doc.lines[el] == _line(text, "<HuntCrossleyForce::ContactParameters>")  # the file's own line
    model, rec = _load_recording(contact)
    assert model.body_names == ("ground", "rod1", "rod2") and model.muscle_names == ("accel_mus",)


def test_one_warning_names_every_force_it_cannot_model(contact):
    model, rec = _load_recording(contact)
    assert len(rec) == 1 and rec[0].category is mx.io.UnsupportedForceWarning
    msg = str(rec[0].message)
    for what in ("tip_contact (HuntCrossleyForce): contact force", "bush (BushingForce): bushing",
                 "accel_mus (Millard2012AccelerationMuscle): muscle class without a force model"):
        assert what in msg, what
    # the coordinate actuators load (ideal torques), so they are not in the list
    assert "Torq1" not in msg and {"Torq1", "Torq2"} <= set(model.actuator_names)
    # warn=False silences the notes, never the forces
    _, rec = _load_recording(contact, warn=False)
    assert len(rec) == 1 and "tip_contact (HuntCrossleyForce)" in str(rec[0].message)
    assert "Torq1" not in str(rec[0].message)


def test_unsupported_forces_error_lists_them_all_with_lines(contact):
    text = contact.read_text()
    with pytest.raises(mx.ModelError) as e:
        mx.load_osim(contact, unsupported_forces="error")
    msg = str(e.value)
    assert f"tip_contact (HuntCrossleyForce): contact force, not supported (line {_line(text, '<HuntCrossleyForce name=')})" in msg
    assert f"bush (BushingForce): bushing, not supported (line {_line(text, '<BushingForce name=')})" in msg
    assert "3 force(s)" in msg
    with pytest.raises(mx.ModelError, match="unsupported_forces must be"):
        mx.load_osim(contact, unsupported_forces="ignore")


SNIPPETS = {
    "spring": ('<SpringGeneralizedForce name="spring"><coordinate>q1</coordinate>'
               "<stiffness>10</stiffness></SpringGeneralizedForce>", "spring (SpringGeneralizedForce): spring"),
    "lig": ('<Blankevoort1991Ligament name="lig"><GeometryPath name="path"><PathPointSet><objects /></PathPointSet>'
            "</GeometryPath><slack_length>0.1</slack_length></Blankevoort1991Ligament>",
            "lig (Blankevoort1991Ligament): ligament"),
    "p2p": ('<PointToPointSpring name="p2p"><socket_body1>/ground</socket_body1><socket_body2>/bodyset/rod2'
            "</socket_body2><stiffness>5</stiffness></PointToPointSpring>", "p2p (PointToPointSpring): spring"),
    "expr": ('<ExpressionBasedCoordinateForce name="expr"><coordinate>q2</coordinate><expression>-q*10'
             "</expression></ExpressionBasedCoordinateForce>", "expr (ExpressionBasedCoordinateForce): expression"),
    "foo": ('<FooForce name="foo"><gain>1</gain></FooForce>', "foo (FooForce): unknown force type"),
}


def _with_forces(tmp_path, xml, name="forces.osim"):
    text = PENDULUM.replace("<objects>\n\t\t\t\t<CoordinateActuator", "<objects>" + xml + "<CoordinateActuator", 1)
    assert xml in text
    path = tmp_path / name
    path.write_text(text)
    return path


def test_hand_written_forces_are_each_named(tmp_path):
    path = _with_forces(tmp_path, "".join(x for x, _ in SNIPPETS.values()))
    _, rec = _load_recording(path)
    assert len(rec) == 1 and rec[0].category is mx.io.UnsupportedForceWarning
    for _, what in SNIPPETS.values():
        assert what in str(rec[0].message), what
    assert "5 force(s) not modelled" in str(rec[0].message)
    # a force switched off in the file changes nothing: a note in the summary, no warning
    off = SNIPPETS["spring"][0].replace("<stiffness>", "<appliesForce>false</appliesForce><stiffness>")
    model, rec = _load_recording(_with_forces(tmp_path, off, "off.osim"))
    assert not any(r.category is mx.io.UnsupportedForceWarning or "spring" in str(r.message) for r in rec)
    assert "disabled in the file" in model.summary()


def test_colon_files_keep_lines_and_safety(tmp_path, contact):
    text = contact.read_text()
    bad = text.replace("</BushingForce>", "</BushingForc>", 1)
    path = tmp_path / "bad.osim"
    path.write_text(bad)
    with pytest.raises(mx.ModelError, match=rf"bad\.osim:{_line(bad, '</BushingForc>')}:\d+: malformed XML"):
        mx.load_osim(path)
    # still the defused parser: entities are refused in a file with :: names too
    xxe = text.replace('<?xml version="1.0" encoding="UTF-8" ?>',
                       '<?xml version="1.0"?>\n<!DOCTYPE m [<!ENTITY e SYSTEM "file:///etc/passwd">]>', 1)
    assert "<!DOCTYPE" in xxe
    xxe = xxe.replace("<credits>", "<credits>&e;", 1)
    path.write_text(xxe)
    with pytest.raises(mx.ModelError, match="unsafe XML"):
        mx.load_osim(path)
    # the placeholder never collides with the file's own text: names holding it survive unchanged
    odd = text.replace('<HuntCrossleyForce name="tip_contact">', '<HuntCrossleyForce name="tip_cc_contact">', 1)
    odd = odd.replace("<credits>", "<credits>_cc_ __cc__ ", 1)
    path.write_text(odd)
    doc = _Doc(path)
    assert "HuntCrossleyForce::ContactParametersSet" in {el.tag for el in doc.root.iter()}
    assert re.search(r"_cc_ __cc__", doc.root.find("Model/credits").text)
    _, rec = _load_recording(path)
    assert "tip_cc_contact (HuntCrossleyForce)" in str(rec[0].message)
