"""ASF/AMC reader, function by function: parse_asf, parse_amc, forward_kinematics, read_asf_amc.

The skeletons here are written inline (a few bones each) so that every expected number can be
worked out by hand from the text: lengths divided by ``:units length``, rotations by 90 degrees
about one axis, the bone's local frame ``C`` and the global turn ``R = R_parent C M C^-1`` as the
module docstring gives them. Rotation matrices are written out below, not taken from the reader.
"""

from __future__ import annotations

import math
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from learning.demos.asf_amc import forward_kinematics, parse_amc, parse_asf, read_asf_amc
from motionmesh.errors import DemonstrationError

DATA = Path(__file__).parent / "data"


def _rx(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return path


def _asf(tmp_path, root="", bones="", hierarchy="root a", units="", name="s.asf") -> Path:
    """An ASF with the given sections (each a dedented block of lines)."""
    text = ""
    if units:
        text += ":units\n" + textwrap.indent(textwrap.dedent(units).strip("\n"), "  ") + "\n"
    text += ":root\n" + textwrap.indent(textwrap.dedent(root).strip("\n"), "  ") + "\n"
    text += ":bonedata\n" + textwrap.indent(textwrap.dedent(bones).strip("\n"), "  ") + "\n"
    text += ":hierarchy\n  begin\n    " + hierarchy + "\n  end\n"
    path = tmp_path / name
    path.write_text(text)
    return path


def _amc(tmp_path, text, name="s.amc") -> Path:
    return _write(tmp_path, name, text)


BONE_A = """
    begin
      name a
      direction 1 0 0
      length 3
    end
"""

# Two bones, every root field given. Lengths / 0.5: root position (2, 4, 6), a 4 long, b 2 long.
# a's direction is (0, 0.5, 0), of norm 0.5: stored as the unit vector (0, 1, 0).
TWO_BONES = """
    :units
      mass 1.0
      length 0.5
      angle deg
    :root
      order TX TY TZ RX RY RZ
      axis XYZ
      position 1 2 3
      orientation 10 20 30
    :bonedata
      begin
        id 1
        name a
        direction 0 0.5 0
        length 2
        axis 0 0 0 XYZ
        dof rx ry rz
        limits (-180 180)
               (-180 180)
               (-180 180)
      end
      (-1 1)
      begin
        id 2
        name b
        direction 1 0 0
        length 1
        axis 0 0 90
        dof rx
      end
    :hierarchy
      begin
        root a
        a b
      end
"""


# ------------------------------------------------------------------------------------ parse_asf


def test_parse_asf_reads_every_field(tmp_path):
    """A '(' line between two bone blocks (a stray limits line) is skipped, and the bone after it read."""
    path = _write(tmp_path, "two.asf", TWO_BONES)
    skel = parse_asf(path)
    assert skel.source == str(path)
    assert skel.length_unit == 0.5 and skel.angle_deg is True
    assert skel.root_order == ["tx", "ty", "tz", "rx", "ry", "rz"]
    assert skel.root_axis_order == "xyz"
    np.testing.assert_array_equal(skel.root_position, [2, 4, 6])
    np.testing.assert_array_equal(skel.root_orientation, [10, 20, 30])  # angles stay in the file's unit
    a, b = skel.bones
    assert (a.name, a.parent, a.dof, a.axis_order, a.length) == ("a", "root", ["rx", "ry", "rz"], "xyz", 4.0)
    np.testing.assert_array_equal(a.direction, [0, 1, 0])
    np.testing.assert_array_equal(a.axis, [0, 0, 0])
    assert (b.name, b.parent, b.dof, b.axis_order, b.length) == ("b", "a", ["rx"], "xyz", 2.0)
    np.testing.assert_array_equal(b.direction, [1, 0, 0])
    np.testing.assert_array_equal(b.axis, [0, 0, 90])


def test_parse_asf_defaults(tmp_path):
    """No :units (length 1, degrees), an empty :root (order tx ty tz rx ry rz, axis XYZ, position and
    orientation 0), a bone with no axis (0 0 0 XYZ) and no dof, a bone of zero direction (kept as 0)."""
    path = _asf(tmp_path, bones=BONE_A + """
        begin
          name z
          direction 0 0 0
          length 5
        end
    """, hierarchy="root a z")
    skel = parse_asf(path)
    assert skel.length_unit == 1.0 and skel.angle_deg is True
    assert skel.root_order == ["tx", "ty", "tz", "rx", "ry", "rz"]
    assert skel.root_axis_order == "xyz"
    np.testing.assert_array_equal(skel.root_position, [0, 0, 0])
    np.testing.assert_array_equal(skel.root_orientation, [0, 0, 0])
    a, z = skel.bones
    assert (a.length, a.dof, a.axis_order) == (3.0, [], "xyz")
    np.testing.assert_array_equal(a.axis, [0, 0, 0])
    np.testing.assert_array_equal(z.direction, [0, 0, 0])
    # Root motion in degrees (the default): root at (1, 2, 3) turned 90 deg about z, so a's
    # direction x becomes y: a's end (1, 2 + 3, 3); z's end is its start.
    amc = _amc(tmp_path, "1\nroot 1 2 3 0 0 90\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        posed = read_asf_amc(amc, path)
    assert posed.joint_names == ("root", "a", "a/end", "z", "z/end")
    np.testing.assert_allclose(posed.positions[0], [[1, 2, 3], [1, 2, 3], [1, 5, 3], [1, 2, 3], [1, 2, 3]],
                               atol=1e-12)


def test_parse_asf_root_lines(tmp_path):
    """Root keys in any case; a 2-token order; a bare ``axis`` line means XYZ."""
    path = _asf(tmp_path, root="""
        ORDER RX TY
        Axis
        POSITION 2 4 6
        orientation 0 0 0
    """, bones=BONE_A, units="length 2")
    skel = parse_asf(path)
    assert skel.root_order == ["rx", "ty"] and skel.root_axis_order == "xyz"
    np.testing.assert_array_equal(skel.root_position, [1, 2, 3])
    # Root values: rx 90 then ty 4 (= 2 length units); a (1.5 long, along x) is not turned by rx.
    posed = read_asf_amc(_amc(tmp_path, "1\nroot 90 4\n"), path)
    np.testing.assert_allclose(posed.positions[0, :3], [[1, 4, 3], [1, 4, 3], [2.5, 4, 3]], atol=1e-12)


def test_root_orientation_and_axis_order(tmp_path):
    """Root ``axis ZYX`` with orientation (90, 0, 90): C = Rx(90) Rz(90) (z first), which takes x to z.
    A root turn of rx = 90 is then R = C Rx(90) C^-1 = Rz(90), a turn about z, and bone a (along y,
    1 long) points along -x: its end is root + (-1, 0, 0). (With XYZ, C would take x to y and R
    would leave a alone; with no C, R = Rx(90) would point a along z.)"""
    path = _asf(tmp_path, root="""
        order TX TY TZ RX
        axis ZYX
        position 0 0 0
        orientation 90 0 90
    """, bones="""
        begin
          name a
          direction 0 1 0
          length 1
        end
    """)
    skel = parse_asf(path)
    assert skel.root_axis_order == "zyx"
    c = _rx(90) @ _rz(90)
    np.testing.assert_allclose(c @ [1, 0, 0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(c @ _rx(90) @ c.T, _rz(90), atol=1e-12)
    values, n = parse_amc(_amc(tmp_path, "1\nroot 5 6 7 90\n"), skel)
    names, pos, rest = forward_kinematics(skel, values, n)
    np.testing.assert_allclose(pos[0], [[5, 6, 7], [5, 6, 7], [4, 6, 7]], atol=1e-12)


def test_bone_axis_order(tmp_path):
    """Bone ``axis 90 0 90 ZYX``: C = Rx(90) Rz(90) takes x to z, so ``dof rx`` of 90 turns the bone
    about z: a (along y) points along -x. ``axis 90 0 90`` with no order is XYZ: C = Rz(90) Rx(90)
    takes x to y, and rx = 90 turns about y, leaving b (along y) where it was."""
    path = _asf(tmp_path, root="order TX TY TZ", bones="""
        begin
          name a
          direction 0 1 0
          length 1
          axis 90 0 90 ZYX
          dof rx
        end
        begin
          name b
          direction 0 1 0
          length 2
          axis 90 0 90
          dof rx
        end
    """, hierarchy="root a b")
    skel = parse_asf(path)
    assert [bone.axis_order for bone in skel.bones] == ["zyx", "xyz"]
    values, n = parse_amc(_amc(tmp_path, "1\nroot 0 0 0\na 90\nb 90\n"), skel)
    _, pos, _ = forward_kinematics(skel, values, n)
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [0, 0, 0], [-1, 0, 0], [0, 0, 0], [0, 2, 0]], atol=1e-12)


def test_parse_asf_dof_tokens(tmp_path):
    """Translation and length dof (tx ty tz l, any case) are accepted; read_asf_amc warns they are ignored."""
    path = _asf(tmp_path, bones="""
        begin
          name a
          direction 1 0 0
          length 3
          dof RX TX TY TZ L
        end
    """)
    skel = parse_asf(path)
    assert skel.bones[0].dof == ["rx", "tx", "ty", "tz", "l"]
    amc = _amc(tmp_path, "1\nroot 0 0 0 0 0 0\na 90 7 8 9 10\n")
    with pytest.warns(UserWarning) as caught:
        posed = read_asf_amc(amc, path)
    assert [str(w.message) for w in caught] == [f"{path}: translation/length dof (l, tx, ty, tz) are ignored"]
    # rx 90 about x leaves a (along x) in place; the translations do not move it.
    np.testing.assert_allclose(posed.positions[0, 2], [3, 0, 0], atol=1e-12)


def test_hierarchy_lines(tmp_path):
    """Hierarchy without begin/end, several kids on one line, parents before children (breadth first)."""
    bones = "".join(f"""
        begin
          name {n}
          direction 1 0 0
          length 1
        end
    """ for n in ("a", "b", "c", "d"))
    skel = parse_asf(_write(tmp_path, "h.asf", ":root\n:bonedata\n" + textwrap.dedent(bones)
                            + ":hierarchy\nb d\nroot a b\na c\n"))
    assert [(bone.name, bone.parent) for bone in skel.bones] == [("a", "root"), ("b", "root"), ("c", "a"),
                                                                   ("d", "b")]


@pytest.mark.parametrize(("text", "message"), [
    (":root\n", "not an ASF skeleton (no :bonedata, :hierarchy)"),
    (":bonedata\n:hierarchy\n", "not an ASF skeleton (no :root)"),
    (":root\n:bonedata\n", "not an ASF skeleton (no :hierarchy)"),
    ("hello\n:root\n", "not an ASF skeleton (no :bonedata, :hierarchy, :root)"),
    (":units\n  length 0\n:root\n:bonedata\n:hierarchy\n", "line 2: :units length must be positive"),
    (":units\n  length -1\n:root\n:bonedata\n:hierarchy\n", "line 2: :units length must be positive"),
    (":units\n  length x\n:root\n:bonedata\n:hierarchy\n", "line 2: bad :units length 'x'"),
    (":units\n  angle grad\n:root\n:bonedata\n:hierarchy\n", "line 2: :units angle must be deg or rad, got 'grad'"),
    (":root\n  order TX QX\n:bonedata\n:hierarchy\n", ":root order has unknown token 'qx'"),
    (":root\n  position 1 2\n:bonedata\n:hierarchy\n", "line 2: :root position needs 3 numbers, got '1 2'"),
    (":root\n  orientation 1 2 x\n:bonedata\n:hierarchy\n",
     "line 2: :root orientation needs 3 numbers, got '1 2 x'"),
    (":root\n:bonedata\n  end\n:hierarchy\n", "line 3: 'end' without 'begin' in :bonedata"),
    (":root\n:bonedata\n  name a\n:hierarchy\n", "line 3: 'name' outside a begin/end bone block"),
    (":root\n:bonedata\n  begin\n  name a\n  direction 1 0\n:hierarchy\n", "line 5: direction needs 3 numbers, got '1 0'"),
    (":root\n:bonedata\n  begin\n  name a\n  length x\n:hierarchy\n", "line 5: length needs 1 numbers, got 'x'"),
    (":root\n:bonedata\n  begin\n  name a\n  axis 0 0\n:hierarchy\n", "line 5: axis needs 3 numbers, got '0 0'"),
    (":root\n:bonedata\n  begin\n  name a\n  axis 0 0 0 XXY\n:hierarchy\n",
     "line 5: axis order must be a permutation of XYZ, got 'XXY'"),
    (":root\n:bonedata\n  begin\n  name a\n  dof rx qq\n:hierarchy\n", "line 5: unknown dof 'qq'"),
    (":root\n:bonedata\n  begin\n  name a\n  direction 1 0 0\n  end\n:hierarchy\n",
     "bone at line 3 has no length"),
    (":root\n:bonedata\n  begin\n  name\n  direction 1 0 0\n  length 1\n  end\n:hierarchy\n",
     "bone at line 3 has no name"),
    (":root\n:bonedata\n  begin\n  name a\n  direction 1 0 0\n:hierarchy\n",
     "truncated ASF: bone at line 3 has no 'end'"),
    (":root\n:bonedata\n  begin\n  name a\n  direction 1 0 0\n  length 1\n  end\n:hierarchy\n  root b\n",
     "line 9: :hierarchy names bone 'b', not in :bonedata"),
    (":root\n:bonedata\n  begin\n  name a\n  direction 1 0 0\n  length 1\n  end\n:hierarchy\n  c a\n",
     "line 9: :hierarchy names bone 'c', not in :bonedata"),
    (":root\n:bonedata\n  begin\n  name a\n  direction 1 0 0\n  length 1\n  end\n:hierarchy\n  begin\n  end\n",
     ":hierarchy attaches no bone to the root"),
])
def test_parse_asf_errors(tmp_path, text, message):
    path = _write(tmp_path, "bad.asf", text)
    with pytest.raises(DemonstrationError) as info:
        parse_asf(path)
    assert str(info.value) == f"{path}: {message}"


def test_empty_files_name_their_kind(tmp_path):
    asf = _write(tmp_path, "e.asf", "\n")
    with pytest.raises(DemonstrationError) as info:
        parse_asf(asf)
    assert str(info.value) == f"{asf}: is empty, expected a ASF skeleton file"
    skel = parse_asf(_asf(tmp_path, bones=BONE_A))
    amc = _write(tmp_path, "e.amc", "  \n")
    with pytest.raises(DemonstrationError) as info:
        parse_amc(amc, skel)
    assert str(info.value) == f"{amc}: is empty, expected a AMC motion file"
    # Only Unicode spaces: not empty bytes, but no line with anything on it, hence no frames.
    blank = tmp_path / "u.amc"
    blank.write_text("\u3000\n\u00a0\n", encoding="utf-8")
    with pytest.raises(DemonstrationError) as info:
        parse_amc(blank, skel)
    assert str(info.value) == f"{blank}: no frames (not an AMC file?)"


# ------------------------------------------------------------------------------------ parse_amc


def test_angle_units(tmp_path):
    """ASF ``angle rad``: axis and motion in radians unless the AMC says :DEGREES. Bone a: axis
    (0, 0, pi/2) = C = Rz(90), which takes x to y, so rx = 90 deg turns a about y: a (along z,
    1 long) points along x. In degrees the same numbers would be a tiny turn."""
    half_pi = repr(math.pi / 2)
    bones = f"""
        begin
          name a
          direction 0 0 1
          length 1
          axis 0 0 {half_pi} XYZ
          dof rx
        end
    """
    path = _asf(tmp_path, root="order TX TY TZ", bones=bones, units="angle RAD")
    skel = parse_asf(path)
    assert skel.angle_deg is False
    end = [1, 0, 0]
    for name, header, value in (("rad.amc", "", half_pi), ("rad2.amc", ":RADIANS\n", half_pi),
                                ("deg.amc", ":degrees\n", "90")):
        values, n = parse_amc(_amc(tmp_path, f"{header}1\nroot 0 0 0\na {value}\n", name), skel)
        np.testing.assert_allclose(values["a"], [[math.pi / 2]], err_msg=name)
        _, pos, _ = forward_kinematics(skel, values, n)
        np.testing.assert_allclose(pos[0, 2], end, atol=1e-12, err_msg=name)
    # ASF in degrees (the default), AMC in radians.
    deg_skel = parse_asf(_asf(tmp_path, root="order TX TY TZ", bones=bones.replace(half_pi, "90"), name="d.asf"))
    for name, header, value in (("r.amc", ":FULLY-SPECIFIED\n:radians\n", half_pi), ("d.amc", "", "90"),
                                ("d2.amc", ":DEGREES\n", "90"), ("d3.amc", ":FULLY-SPECIFIED\n", "90")):
        values, n = parse_amc(_amc(tmp_path, f"{header}1\nroot 0 0 0\na {value}\n", name), deg_skel)
        np.testing.assert_allclose(values["a"], [[math.pi / 2]], err_msg=name)
        _, pos, _ = forward_kinematics(deg_skel, values, n)
        np.testing.assert_allclose(pos[0, 2], end, atol=1e-12, err_msg=name)


def test_parse_amc_values_and_units(tmp_path):
    """Translations divided by the length unit (0.5), angles to radians, frames placed by number
    (2 and 4: frame 3 is NaN), dof in the file's order."""
    skel = parse_asf(_write(tmp_path, "two.asf", TWO_BONES))
    amc = _amc(tmp_path, """
        # comment
        :FULLY-SPECIFIED
        :DEGREES
        2
        root 1 2 3 90 0 -90
        a 0 180 0
        b 45
        4
        root 0 0 0 0 0 0
        a 0 0 0
        b 0
    """)
    values, n = parse_amc(amc, skel)
    assert n == 3 and set(values) == {"root", "a", "b"}
    np.testing.assert_allclose(values["root"][0], [2, 4, 6, math.pi / 2, 0, -math.pi / 2])
    np.testing.assert_allclose(values["a"][0], [0, math.pi, 0])
    np.testing.assert_allclose(values["b"][0], [math.pi / 4])
    assert np.isnan(values["root"][1]).all() and np.isnan(values["b"][1]).all()
    np.testing.assert_array_equal(values["root"][2], np.zeros(6))


def _frames(*frames: tuple[int, str]) -> str:
    return "".join(f"{number}\n{body}" for number, body in frames)


@pytest.mark.parametrize(("amc", "message"), [
    (_frames((1, "root 0 0 0 0 0 0\n"), (1, "root 0 0 0 0 0 0\n")), "frame numbers are not increasing"),
    (_frames((1, "root 0 0 0 0 0 0\n"), (3, "root 0 0 0 0 0 0\n"), (2, "root 0 0 0 0 0 0\n")),
     "frame numbers are not increasing"),
    (_frames((1, "root 0 0 0 0 0 0\nfoo\n")), "line 3: bone 'foo' is not in {asf} (wrong .asf for this .amc?)"),
    ("root 0 0 0 0 0 0\n", "line 1: not an AMC file (expected a frame number, found 'root 0 0 0 0 0 0')"),
    (_frames((1, "root 0 0 0 0 0 0\na 1 2\n"), (2, "root 0 0 0 0 0 0\na 1 2 3\n")),
     "line 3: a has 2 values, {asf} gives it 3 dof"),
    (_frames((1, "root 0 0 0 0 0 0\na 1 2 3 4\n")), "line 3: a has 4 values, {asf} gives it 3 dof"),
    (_frames((1, "root 0 0 0 0 0 0\na 1 2\n")), "truncated AMC: frame 1 ends mid-line (a has 2 of 3 values)"),
    (_frames((1, "root 0 0 0 0 0 0\na 1 x 3\n")), "line 3: a values are not numbers"),
    (":DEGREES\n", "no frames (not an AMC file?)"),
    (_frames((1, "root 0 0 0 0 0 0\na 0 0 0\n"), (2, "root 0 0 0 0 0 0\n"), (3, "root 0 0 0 0 0 0\na 0 0 0\n")),
     "line 4: frame 2 lacks a"),
    (_frames((1, "root 0 0 0 0 0 0\n"), (2, "a 0 0 0\n"), (3, "root 0 0 0 0 0 0\na 0 0 0\n")),
     "line 1: frame 1 lacks a"),
    (_frames((1, "root 0 0 0 0 0 0\na 0 0 0\n"), (2, "root 0 0 0 0 0 0\na 0 0 0\n"), (3, "root 0 0 0 0 0 0\n")),
     "truncated AMC: last frame 3 lacks a"),
    (_frames((1, "a 0 0 0\nb 0\n"), (2, "a 0 0 0\nb 0\n")), "frames carry no root values"),
])
def test_parse_amc_errors(tmp_path, amc, message):
    asf = _write(tmp_path, "two.asf", TWO_BONES)
    skel = parse_asf(asf)
    path = _amc(tmp_path, amc)
    with pytest.raises(DemonstrationError) as info:
        parse_amc(path, skel)
    assert str(info.value) == f"{path}: {message.format(asf=asf)}"


def test_root_without_dof(tmp_path):
    """An empty root ``order``: the root has no dof, so an AMC without root lines is complete and the
    root stays at its position (2, 0, 0). A root with one dof must be in the frames."""
    bones = """
        begin
          name a
          direction 0 1 0
          length 1
          dof rx
        end
    """
    skel = parse_asf(_asf(tmp_path, root="order\nposition 2 0 0", bones=bones))
    assert skel.root_order == []
    values, n = parse_amc(_amc(tmp_path, "1\na 90\n2\na 0\n"), skel)
    names, pos, _ = forward_kinematics(skel, values, n)
    np.testing.assert_allclose(pos[:, 2], [[2, 0, 1], [2, 1, 0]], atol=1e-12)  # rx 90 takes y to z
    one = parse_asf(_asf(tmp_path, root="order TY", bones=bones, name="one.asf"))
    path = _amc(tmp_path, "1\na 90\n", name="one.amc")
    with pytest.raises(DemonstrationError) as info:
        parse_amc(path, one)
    assert str(info.value) == f"{path}: frames carry no root values"


# ----------------------------------------------------------------------------- forward_kinematics


def test_forward_kinematics_chain_and_rest(tmp_path):
    """TWO_BONES (lengths / 0.5): root (2, 4, 6) + translation; a 4 long along y, b 2 long along x
    with axis (0, 0, 90), C = Rz(90) (x to y). Frame 1: all zero: a/end (2, 8, 6), b/end (4, 8, 6).
    Frame 2: root moved by 1 / 0.5 = 2 along x (its turn stays zero, so its orientation cancels);
    a rx = 90 (y to z): a/end = (4, 4, 6) + 4 z = (4, 4, 10); b rx = 90 about C's x, which is y:
    R_b = R_a C Rx(90) C^-1 = Rx(90) Ry(90) takes x to -z and then to y: b/end = (4, 4, 10) + 2 y.
    The rest pose is the frame-1 pose (the root's position, no translation, no turns)."""
    skel = parse_asf(_write(tmp_path, "two.asf", TWO_BONES))
    amc = _amc(tmp_path, "1\nroot 0 0 0 0 0 0\na 0 0 0\nb 0\n2\nroot 1 0 0 0 0 0\na 90 0 0\nb 90\n")
    values, n = parse_amc(amc, skel)
    names, pos, rest = forward_kinematics(skel, values, n)
    assert names == ("root", "a", "a/end", "b", "b/end")
    np.testing.assert_allclose(_rz(90) @ _rx(90) @ _rz(-90), _ry(90), atol=1e-12)  # C Rx C^-1 for b
    np.testing.assert_allclose(_rx(90) @ _ry(90) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(pos[0], [[2, 4, 6], [2, 4, 6], [2, 8, 6], [2, 8, 6], [4, 8, 6]], atol=1e-12)
    np.testing.assert_allclose(pos[1], [[4, 4, 6], [4, 4, 6], [4, 4, 10], [4, 4, 10], [4, 6, 10]], atol=1e-12)
    assert rest.shape == (5, 3)
    np.testing.assert_allclose(rest, [[2, 4, 6], [2, 4, 6], [2, 8, 6], [2, 8, 6], [4, 8, 6]], atol=1e-12)
    # read_asf_amc hands the same rest pose on.
    posed = read_asf_amc(amc, _write(tmp_path, "two.asf", TWO_BONES))
    np.testing.assert_allclose(posed.rest, rest, atol=1e-12)
    assert posed.rate_hz == 120.0 and posed.source == str(amc)


def test_forward_kinematics_without_values(tmp_path):
    """No values at all (every dof held at zero): each frame is the rest pose, at the root position;
    a bone with rotation dof but no values, or with only a translation dof, is not turned."""
    skel = parse_asf(_asf(tmp_path, root="position 0 1 0", bones="""
        begin
          name a
          direction 0 1 0
          length 2
          dof rx
        end
        begin
          name b
          direction 1 0 0
          length 1
          dof tx
        end
    """, hierarchy="root a\na b"))
    names, pos, rest = forward_kinematics(skel, {}, 2)
    expected = [[0, 1, 0], [0, 1, 0], [0, 3, 0], [0, 3, 0], [1, 3, 0]]
    np.testing.assert_allclose(pos, [expected, expected], atol=1e-12)
    np.testing.assert_allclose(rest, expected, atol=1e-12)
    # The same through an AMC that gives root and b values but leaves a out (held at zero).
    values, n = parse_amc(_amc(tmp_path, "1\nroot 1 0 0 0 0 0\nb 5\n"), skel)
    _, pos, _ = forward_kinematics(skel, values, n)
    np.testing.assert_allclose(pos[0], np.array(expected) + [1, 0, 0], atol=1e-12)


def test_root_translation_only(tmp_path):
    """Root ``order TX TY TZ``: no root rotation; the translation goes to its own axis each."""
    skel = parse_asf(_asf(tmp_path, root="order TZ TX TY", bones=BONE_A))
    values, n = parse_amc(_amc(tmp_path, "1\nroot 1 2 3\n"), skel)
    _, pos, _ = forward_kinematics(skel, values, n)
    np.testing.assert_allclose(pos[0], [[2, 3, 1], [2, 3, 1], [5, 3, 1]], atol=1e-12)


def test_fixture_pose_matches_hand_numbers():
    """cmu_pose frame 2 in file inches (lengths / 0.45): knee (6, 18, 3), ankle (6, 18, 19), as worked
    out in tests/test_importers.py::test_asf_amc_known_pose, here straight from forward_kinematics."""
    posed = read_asf_amc(DATA / "cmu_pose.amc", DATA / "cmu_pose.asf")
    names = list(posed.joint_names)
    np.testing.assert_allclose(posed.positions[1, names.index("ltibia")], [6, 18, 3], atol=1e-9)
    np.testing.assert_allclose(posed.positions[1, names.index("lfoot")], [6, 18, 19], atol=1e-9)
    np.testing.assert_allclose(posed.rest[names.index("ltibia")], [4, -16, 0], atol=1e-9)  # 4 left, 16 down


# ---------------------------------------------------------------------------------- read_asf_amc


def test_read_asf_amc_rate(tmp_path):
    path = _asf(tmp_path, bones=BONE_A)
    amc = _amc(tmp_path, "1\nroot 0 0 0 0 0 0\n")
    assert read_asf_amc(amc, path).rate_hz == 120.0
    assert read_asf_amc(amc, path, rate_hz=0.5).rate_hz == 0.5
    for bad in (0, -1.0):
        with pytest.raises(DemonstrationError) as info:
            read_asf_amc(amc, path, rate_hz=bad)
        assert str(info.value) == f"{amc}: rate must be positive, got {bad}"


def test_rotation_dof_alone_give_no_warning(tmp_path):
    path = _write(tmp_path, "two.asf", TWO_BONES)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_asf_amc(_amc(tmp_path, "1\nroot 0 0 0 0 0 0\na 0 0 0\nb 0\n"), path)
