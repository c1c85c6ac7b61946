"""Hand model (URDF loading) and kinematics, against Pinocchio loaded from the same URDF.

Pinocchio orders its joints depth-first, we order them as the URDF file does: every comparison
maps joints by name (``PinOracle``). Two hands are checked: the paper hand
``configs/hands/yashima3f.urdf`` and a random branching tree written with its links and joints
shuffled in the file, with tilted joint, inertial and collision origins and oblique axes.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import hypothesis.extra.numpy as hnp
import jax
import numpy as np
import pinocchio as pin
import pytest
from _oracles import PinOracle, random_tree_urdf
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxmanip import ConfigError, forward_kinematics, load_hand, plate_frames, point_jacobian
from jaxmanip.kernels.hand import (
    angular_jacobian_from_frames,
    com_positions,
    point_jacobian_from_frames,
    rpy_matrix,
    visual_boxes,
)

URDF = Path(__file__).resolve().parents[1] / "configs" / "hands" / "yashima3f.urdf"
TOL = 1e-12  # float64 kinematics vs Pinocchio (measured worst 1.4e-15)
FD_TOL = 1e-8  # central differences, h = 1e-6

_fk = jax.jit(forward_kinematics)
_plates = jax.jit(plate_frames)
_pjac = jax.jit(point_jacobian_from_frames)
_wjac = jax.jit(angular_jacobian_from_frames)


# ----------------------------------------------------------------------------- oracle


@pytest.fixture(scope="module")
def hand():
    hm = load_hand(URDF)
    return hm, PinOracle(hm, URDF)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    path = tmp_path_factory.mktemp("tree") / "tree.urdf"
    path.write_text(random_tree_urdf(7))
    hm = load_hand(path)
    return hm, PinOracle(hm, path)


def q_strategy(n):
    return hnp.arrays(np.float64, n, elements=st.floats(-math.pi, math.pi))


point_strategy = hnp.arrays(np.float64, 3, elements=st.floats(-0.3, 0.3))


def fk_np(hm, q):
    R, p = _fk(hm, np.asarray(q, np.float64))
    return np.asarray(R), np.asarray(p)


# ----------------------------------------------------------------------------- structure


def test_yashima_structure(hand):
    hm, orc = hand
    assert hm.root_name == "palm"
    assert hm.n_joints == 9 and hm.n_fingers == 3
    names = [f"f{f}_joint{k}" for f in (1, 2, 3) for k in (1, 2, 3)]
    assert hm.joint_names == tuple(names)  # q order = file order
    assert hm.finger_joints == ((0, 1, 2), (3, 4, 5), (6, 7, 8))
    assert hm.link_names[list(hm.leaf)[0]] == "f1_link3"
    pm = orc.pm
    # Pinocchio's root body (the universe, fixed base) is the palm, at the identity.
    palm = pm.frames[pm.getFrameId("palm", pin.BODY)]
    assert palm.parentJoint == 0
    np.testing.assert_array_equal(palm.placement.homogeneous, np.eye(4))
    np.testing.assert_allclose(hm.mass, 0.5)
    np.testing.assert_allclose(np.rad2deg(hm.lower[:3]), [-60, 45, -150], atol=1e-6)
    np.testing.assert_allclose(np.rad2deg(hm.upper[:3]), [60, 135, -10], atol=1e-6)
    np.testing.assert_allclose(hm.effort[:3], [1, 2, 2])


def test_tree_structure(tree):
    """File order decides q order and finger order; Pinocchio's differs and is mapped by name."""
    hm, orc = tree
    text = Path(hm.urdf_path).read_text()
    root = ET.fromstring(text)
    assert hm.joint_names == tuple(j.get("name") for j in root.findall("joint"))
    leaf_order = [ln.get("name") for ln in root.findall("link") if ln.find("collision") is not None]
    assert [hm.link_names[j] for j in hm.leaf] == leaf_order
    assert hm.root_name == "palm" and hm.n_fingers == 4
    for chain in hm.finger_joints:  # root to leaf, each a child of the previous
        assert hm.parent[chain[0]] == -1
        assert all(hm.parent[b] == a for a, b in zip(chain, chain[1:], strict=False))
    assert list(orc.iq) != list(range(hm.n_joints)), "the test needs an order Pinocchio changes"


# ----------------------------------------------------------------------------- poses


def _check_poses(hm, orc, q):
    R, p = fk_np(hm, q)
    data = orc.kinematics(q)
    for j in range(hm.n_joints):
        oMi = data.oMi[orc.jid[j]]
        oMf = data.oMf[orc.body[j]]
        np.testing.assert_allclose(R[j], oMi.rotation, atol=TOL)
        np.testing.assert_allclose(p[j], oMi.translation, atol=TOL)
        np.testing.assert_allclose(R[j], oMf.rotation, atol=TOL)
        np.testing.assert_allclose(p[j], oMf.translation, atol=TOL)
    # centres of mass: Pinocchio's inertia lever in the joint frame
    c = np.asarray(com_positions(hm, R, p))
    for j in range(hm.n_joints):
        lever = orc.pm.inertias[orc.jid[j]].lever
        np.testing.assert_allclose(c[j], data.oMi[orc.jid[j]].act(lever), atol=TOL)
        np.testing.assert_allclose(hm.mass[j], orc.pm.inertias[orc.jid[j]].mass, rtol=1e-15)
        np.testing.assert_allclose(hm.inertia[j], orc.pm.inertias[orc.jid[j]].inertia, atol=1e-15)


@given(q=q_strategy(9))
def test_link_poses_vs_pinocchio(hand, q):
    _check_poses(*hand, q)


@settings(max_examples=15)
@given(q=q_strategy(8))
def test_link_poses_vs_pinocchio_tree(tree, q):
    _check_poses(*tree, q)


# ----------------------------------------------------------------------------- Jacobians


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _check_point_jacobian(hm, orc, q, link, local):
    R, p = fk_np(hm, q)
    x = R[link] @ local + p[link]
    Jv = np.asarray(_pjac(hm, R, p, link, x))
    Jw = np.asarray(_wjac(hm, R, link))
    data = orc.kinematics(q)
    J6 = pin.getJointJacobian(orc.pm, data, orc.jid[link], pin.LOCAL_WORLD_ALIGNED)
    lin = J6[:3] - _skew(x - data.oMi[orc.jid[link]].translation) @ J6[3:]  # shift to the point
    np.testing.assert_allclose(Jv, orc.cols(lin), atol=TOL)
    np.testing.assert_allclose(Jw, orc.cols(J6[3:]), atol=TOL)
    # the convenience wrapper agrees
    np.testing.assert_allclose(np.asarray(point_jacobian(hm, q, link, x)), Jv, atol=1e-15)

    # finite differences of forward kinematics: the material point, and the rotation
    h = 1e-6
    Jv_fd, Jw_fd = np.zeros_like(Jv), np.zeros_like(Jw)
    for k in range(hm.n_joints):
        e = np.zeros(hm.n_joints)
        e[k] = h
        Rp, pp = fk_np(hm, q + e)
        Rm, pm_ = fk_np(hm, q - e)
        Jv_fd[:, k] = ((Rp[link] @ local + pp[link]) - (Rm[link] @ local + pm_[link])) / (2 * h)
        W = (Rp[link] - Rm[link]) / (2 * h) @ R[link].T  # = skew(omega_k)
        Jw_fd[:, k] = [W[2, 1], W[0, 2], W[1, 0]]
    np.testing.assert_allclose(Jv, Jv_fd, atol=FD_TOL)
    np.testing.assert_allclose(Jw, Jw_fd, atol=FD_TOL)


@given(q=q_strategy(9), link=st.integers(0, 8), local=point_strategy)
def test_point_and_angular_jacobians(hand, q, link, local):
    _check_point_jacobian(*hand, q, link, local)


@settings(max_examples=15)
@given(q=q_strategy(8), link=st.integers(0, 7), local=point_strategy)
def test_point_and_angular_jacobians_tree(tree, q, link, local):
    _check_point_jacobian(*tree, q, link, local)


@given(q=q_strategy(9), uv=hnp.arrays(np.float64, 2, elements=st.floats(-0.5, 0.5)))
def test_plate_face_point_jacobians_vs_pinocchio_frames(hand, q, uv):
    """Points of the contact face (centre + u, v along the box x, y) as Pinocchio frames."""
    hm, orc = hand
    pm = orc.pm.copy()  # do not add frames to the shared model
    R, p = fk_np(hm, q)
    Rb, face = (np.asarray(a) for a in _plates(hm, R, p))
    for f, leaf in enumerate(hm.leaf):
        half = hm.plate_size[f] / 2
        local_box = np.array([uv[0] * 2 * half[0], uv[1] * 2 * half[1], half[2]])
        local = hm.plate_R[f] @ local_box + hm.plate_p[f]  # in the leaf link frame
        body = pm.frames[orc.body[leaf]]
        pm.addFrame(
            pin.Frame(
                f"face{f}",
                body.parentJoint,
                orc.body[leaf],
                body.placement * pin.SE3(np.eye(3), local),
                pin.FrameType.OP_FRAME,
            )
        )
    data = pm.createData()
    pin.computeJointJacobians(pm, data, orc.q(q))
    pin.updateFramePlacements(pm, data)
    for f, leaf in enumerate(hm.leaf):
        fid = pm.getFrameId(f"face{f}")
        x = face[f] + Rb[f] @ np.array(
            [uv[0] * hm.plate_size[f, 0], uv[1] * hm.plate_size[f, 1], 0]
        )
        np.testing.assert_allclose(x, data.oMf[fid].translation, atol=TOL)
        J6 = pin.getFrameJacobian(pm, data, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(np.asarray(_pjac(hm, R, p, leaf, x)), orc.cols(J6[:3]), atol=TOL)
        np.testing.assert_allclose(np.asarray(_wjac(hm, R, leaf)), orc.cols(J6[3:]), atol=TOL)


# ----------------------------------------------------------------------------- plates


def _urdf_boxes(path):
    """(origin R, origin xyz, size) of each leaf link's collision box, read straight from the XML."""
    root = ET.parse(path).getroot()
    out = {}
    for ln in root.findall("link"):
        col = ln.find("collision")
        if col is None:
            continue
        o = col.find("origin")
        xyz = [float(v) for v in o.get("xyz").split()]
        rpy = [float(v) for v in o.get("rpy", "0 0 0").split()]
        size = [float(v) for v in col.find("geometry/box").get("size").split()]
        out[ln.get("name")] = (rpy_matrix(rpy), np.array(xyz), np.array(size))
    return out


def test_plate_numbers_from_urdf(hand):
    hm, _ = hand
    boxes = _urdf_boxes(URDF)
    assert [hm.link_names[j] for j in hm.leaf] == ["f1_link3", "f2_link3", "f3_link3"]
    for f, leaf in enumerate(hm.leaf):
        Rb, xyz, size = boxes[hm.link_names[leaf]]
        np.testing.assert_allclose(hm.plate_R[f], Rb, atol=1e-15)
        np.testing.assert_allclose(hm.plate_p[f], xyz, atol=1e-15)
        np.testing.assert_allclose(hm.plate_size[f], size, atol=1e-15)
        # the documented plate: 0.2 m along link 3, 0.07 m wide, face through the link axis
        np.testing.assert_allclose(size[:2], [0.2, 0.07])
        np.testing.assert_allclose(xyz + Rb[:, 2] * size[2] / 2, [0.1, 0, 0], atol=1e-15)


def _check_plates(hm, orc, q):
    R, p = fk_np(hm, q)
    Rb, face = (np.asarray(a) for a in _plates(hm, R, p))
    data = orc.kinematics(q)
    boxes = _urdf_boxes(hm.urdf_path)
    for f, leaf in enumerate(hm.leaf):
        Rc, xyz, size = boxes[hm.link_names[leaf]]
        oMl = data.oMf[orc.body[leaf]]
        # box frame from Pinocchio's link pose and the URDF numbers
        Rbox = oMl.rotation @ Rc
        centre = oMl.act(xyz)
        np.testing.assert_allclose(Rb[f], Rbox, atol=TOL)
        np.testing.assert_allclose(Rb[f] @ Rb[f].T, np.eye(3), atol=TOL)
        # the face centre is on the box's +z face: box coordinates (0, 0, +h/2)
        np.testing.assert_allclose(Rbox.T @ (face[f] - centre), [0, 0, size[2] / 2], atol=TOL)
        # the normal (column 2) is the box +z axis, pointing out of the face
        np.testing.assert_allclose(Rb[f][:, 2], Rbox[:, 2], atol=TOL)


@given(q=q_strategy(9))
def test_plate_frames_on_box_face(hand, q):
    _check_plates(*hand, q)


@settings(max_examples=15)
@given(q=q_strategy(8))
def test_plate_frames_on_box_face_tree(tree, q):
    _check_plates(*tree, q)


def test_plate_frames_at_design_grasp(hand):
    """docs/design.md, "The system": q = (0, 118.19, -84.31) deg per finger puts the face
    centres at the ellipse angle -50 deg of the object at (0, 0, 0.3546): radius 0.1286 m,
    height 0.2320 m, azimuths 0/120/240 deg, inward normals about -0.557 radial + 0.830 up."""
    hm, _ = hand
    q = np.zeros(hm.n_joints)
    for chain in hm.finger_joints:
        q[list(chain)] = np.deg2rad([0.0, 118.19, -84.31])
    R, p = fk_np(hm, q)
    Rb, face = (np.asarray(a) for a in _plates(hm, R, p))
    for f, az in enumerate((0.0, 120.0, 240.0)):
        radial = np.array([math.cos(math.radians(az)), math.sin(math.radians(az)), 0.0])
        tangent = np.array([-radial[1], radial[0], 0.0])
        c, n = face[f], Rb[f][:, 2]
        assert abs(c @ radial - 0.1286) < 2e-4
        assert abs(c[2] - 0.2320) < 2e-4
        assert abs(c @ tangent) < 1e-7  # exactly in the finger plane at azimuth az
        np.testing.assert_allclose([n @ radial, n[2], n @ tangent], [-0.557, 0.830, 0.0], atol=1e-3)
        # the plate's long side runs along link 3 (box x), its width along the plane normal
        assert abs(Rb[f][:, 1] @ tangent) > 1 - 1e-9


# ----------------------------------------------------------------------------- load errors


def _mini(*, box=True, limit=True, mass="0.5") -> str:
    inertia = '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>'
    plate = (
        '<collision><origin xyz="0.05 0 -0.005" rpy="0 0 0"/>'
        '<geometry><box size="0.1 0.03 0.01"/></geometry></collision>'
        if box
        else ""
    )
    lim = '<limit lower="-1" upper="1" effort="1" velocity="1"/>' if limit else ""
    return f"""<?xml version="1.0"?>
<robot name="mini">
  <link name="palm"/>
  <link name="l1"><inertial><mass value="0.5"/>{inertia}</inertial></link>
  <link name="l2"><inertial><origin xyz="0.05 0 0"/><mass value="{mass}"/>{inertia}</inertial>{plate}</link>
  <joint name="j1" type="revolute"><parent link="palm"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0" rpy="0.1 0.2 0.3"/><axis xyz="0 1 0"/>{lim}</joint>
</robot>
"""


def test_mini_urdf_loads(tmp_path):
    path = tmp_path / "mini.urdf"
    path.write_text(_mini())
    hm = load_hand(path)
    assert hm.joint_names == ("j1", "j2") and hm.leaf == (1,) and hm.finger_joints == ((0, 1),)
    _check_poses(hm, PinOracle(hm, path), np.array([0.3, -0.7]))


def _raises(path, *fragments):
    with pytest.raises(ConfigError) as err:
        load_hand(path)
    msg = str(err.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg
    return msg


@pytest.mark.parametrize(
    "kwargs, fragments",
    [
        (dict(box=False), ["link[l2].collision", "box"]),
        (dict(limit=False), ["joint[j2].limit", "missing"]),
        (dict(mass="-0.5"), ["link[l2].inertial.mass", "-0.5"]),
        (dict(mass="0"), ["link[l2].inertial.mass"]),
    ],
)
def test_load_errors_name_file_and_element(tmp_path, kwargs, fragments):
    path = tmp_path / "bad.urdf"
    path.write_text(_mini(**kwargs))
    _raises(path, *fragments)


def test_load_missing_file(tmp_path):
    _raises(tmp_path / "nope.urdf", "not found")


def test_load_malformed_xml(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text(_mini().replace("</robot>", "</robt>"))
    _raises(path, "malformed", "line")


# ----------------------------------------------------------------------------- visual boxes


def _visuals(size="0.1 0.02 0.04", rpy="0.3 -0.2 0.5") -> str:
    return f"""<?xml version="1.0"?>
<robot name="visuals">
  <link name="palm"><visual><geometry><box size="1 1 1"/></geometry></visual></link>
  <link name="l1">
    <visual><origin xyz="0.05 0 0.01" rpy="{rpy}"/><geometry><box size="{size}"/></geometry></visual>
    <visual><geometry><cylinder radius="0.01" length="0.1"/></geometry></visual>
  </link>
  <link name="l2"><visual><geometry><box size="0.2 0.07 0.01"/></geometry></visual></link>
</robot>
"""


def test_visual_boxes_frames_and_half_sizes():
    # indices from link_names, boxes in file order; the palm (not named) and the cylinder skipped
    boxes = visual_boxes(_visuals(), ("l2", "l1"))
    assert [b[0] for b in boxes] == [1, 0]
    _, R, p, half = boxes[0]
    np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(0.3, -0.2, 0.5), atol=1e-15)
    np.testing.assert_array_equal(p, [0.05, 0.0, 0.01])
    np.testing.assert_allclose(half, [0.05, 0.01, 0.02], rtol=1e-15)
    _, R, p, half = boxes[1]  # no <origin>: the link frame
    np.testing.assert_array_equal(R, np.eye(3))
    np.testing.assert_array_equal(p, np.zeros(3))
    np.testing.assert_allclose(half, [0.1, 0.035, 0.005], rtol=1e-15)
    # the paper hand: one visual box per moving link
    hand = load_hand(URDF)
    assert [b[0] for b in visual_boxes(URDF.read_text(), hand.link_names)] == list(
        range(hand.n_joints)
    )


@pytest.mark.parametrize(
    "kwargs, fragments",
    [
        (dict(size="0.1 x 0.04"), ["link[l1].visual.box.size", "0.1 x 0.04"]),
        (dict(size="0.1 0.02"), ["link[l1].visual.box.size", "3"]),
        (dict(size="0.1 0 0.04"), ["link[l1].visual.box.size", "must be > 0"]),
        (dict(rpy="0 0 nan"), ["link[l1].visual.origin.rpy", "finite"]),
    ],
)
def test_visual_boxes_errors_name_file_and_element(kwargs, fragments):
    with pytest.raises(ConfigError) as err:
        visual_boxes(_visuals(**kwargs), ("l1",), file="hands/v.urdf")
    msg = str(err.value)
    assert msg.startswith("hands/v.urdf: "), msg
    for frag in fragments:
        assert frag in msg, msg
    with pytest.raises(ConfigError, match="malformed URDF XML"):
        visual_boxes("<robot>", ("l1",))
