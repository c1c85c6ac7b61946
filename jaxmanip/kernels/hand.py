"""The hand: URDF -> static model (host), and its kinematics (pure; the public kernels
:func:`forward_kinematics`, :func:`point_jacobian`, :func:`plate_frames` are jitted at their
boundary, inlined when called from jitted code; the URDF parsing is host-side).

A hand is a tree of revolute joints rooted at the palm frame {U} (the URDF's root link); fixed
joints weld their child link to its parent. Each movable joint ``j`` moves exactly one child
body (its link and the links fixed to it), also indexed ``j``; joint order is the URDF's file
order, and so is the order of ``q``. A finger is the chain ending at a leaf body that carries
one collision ``<sphere>`` (a round tip) or else exactly one collision ``<box>`` (the plate,
whose +z face in the collision frame is the contact face; docs/design.md, "Hand model and
configs", "Round fingertips"). Fingers are ordered as their leaf links appear in the file.

Kinematics follow the paper's section II: link poses in {U}, and point Jacobians mapping joint
velocities to the velocity of a material point of a link (the ``J_ij`` of eq. 1).
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError
from ._pytree import pytree_dataclass, static
from .linalg import take_rows


@pytree_dataclass
class HandModel:
    """Static hand model. ``J`` movable joints (= moving links), ``F`` fingers.

    Attributes (shape):
      origin_R     (J, 3, 3)  joint origin rotation in the parent link frame
      origin_p     (J, 3)     joint origin position in the parent link frame
      axis         (J, 3)     unit joint axis in the joint frame
      lower, upper (J,)       position limits [rad]
      effort       (J,)       torque limits [N m]
      velocity     (J,)       speed limits [rad/s]
      mass         (J,)       link masses [kg]
      com          (J, 3)     link centre of mass in the link frame
      inertia      (J, 3, 3)  link inertia about its com, link frame axes
      plate_R      (F, 3, 3)  plate (collision box) frame in its leaf link frame
      plate_p      (F, 3)
      plate_size   (F, 3)     full box extents; contact face is +z at plate_size[2] / 2
      tip_radius   (F,)       0: the tip is a plate (the box above); r > 0: a sphere of radius
                              r centred at plate_p (the box its bounding cube, 2 r a side),
                              touching on its usable cap around the frame's +z ...
      tip_cap      (F,)       ... of this half-angle [rad] (0 for a plate; docs/design.md,
                              "Round fingertips")
      tip_hull     (F, 8, 3)  a round tip's link body: the corners of its largest collision box
                              in the leaf link frame (8 copies of the sphere's centre without
                              one; a plate's: of its plate), checked against the object
      link_radius  (J,)       the thickness of each link about its axis [m]: the largest
                              cross-section radius of its body's collision boxes (the tip's
                              excepted); 0 without any (the clearance points' balls)
    Static:
      parent       (J,)  parent joint index of each joint (-1: palm); parents come first in
                         ``order``
      order        (J,)  a topological order of the joints
      finger_joints (F, n) joint indices of each finger, root to leaf
      leaf         (F,)  leaf link (joint) index of each finger
      round_tips   (F,)  bool: finger f ends in a sphere (``tip_radius[f] > 0``), for Python
                         branches in traced code
      joint_names, link_names, root_name, urdf_path
    """

    origin_R: np.ndarray
    origin_p: np.ndarray
    axis: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    plate_R: np.ndarray
    plate_p: np.ndarray
    plate_size: np.ndarray
    tip_radius: np.ndarray
    tip_cap: np.ndarray
    tip_hull: np.ndarray
    link_radius: np.ndarray
    parent: tuple = static()
    order: tuple = static()
    finger_joints: tuple = static()
    leaf: tuple = static()
    round_tips: tuple = static()
    joint_names: tuple = static()
    link_names: tuple = static()
    root_name: str = static()
    urdf_path: str = static()

    @property
    def n_joints(self) -> int:
        return len(self.parent)

    @property
    def n_fingers(self) -> int:
        return len(self.leaf)

    def ancestors(self) -> np.ndarray:
        """(J, J) bool: ``anc[l, j]`` is True when joint ``j`` moves link ``l``."""
        n = self.n_joints
        anc = np.zeros((n, n), bool)
        for l in range(n):
            j = l
            while j >= 0:
                anc[l, j] = True
                j = self.parent[j]
        return anc


# ----------------------------------------------------------------------------- URDF (host)


def rpy_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _floats(file, key, text, n):
    try:
        vals = [float(v) for v in (text or "").split()]
    except ValueError:
        raise ConfigError(file, key, f"expected {n} numbers, got {text!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ConfigError(file, key, f"expected {n} finite numbers, got {text!r}")
    return vals


def _origin(file, key, elem):
    o = elem.find("origin") if elem is not None else None
    if o is None:
        return np.eye(3), np.zeros(3)
    xyz = _floats(file, key + ".origin.xyz", o.get("xyz", "0 0 0"), 3)
    rpy = _floats(file, key + ".origin.rpy", o.get("rpy", "0 0 0"), 3)
    return rpy_matrix(rpy), np.array(xyz)


class _UrdfJoint(NamedTuple):
    """A ``<joint>`` of the URDF, as read (host-side)."""

    name: str
    type: str  # "revolute", "continuous" or "fixed"
    parent: str  # parent link name
    child: str  # child link name (the moving link)
    element: ET.Element


def _parse_urdf(path: Path) -> ET.Element:
    """The ``<robot>`` root element of the URDF file ``path``."""
    file = str(path)
    if not path.is_file():
        raise ConfigError(file, "", "hand model (URDF) file not found")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ConfigError(file, "", f"malformed URDF XML: {e}") from None
    if root.tag != "robot":
        raise ConfigError(file, "", f"root element must be <robot>, got <{root.tag}>")
    return root


def _read_links(file: str, root: ET.Element) -> tuple[dict[str, ET.Element], list[str]]:
    """The ``<link>`` elements by name, and their names in file order."""
    links = {}
    link_order = []
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise ConfigError(file, "link", "a <link> has no name")
        links[name] = el
        link_order.append(name)
    return links, link_order


def _read_joints(file: str, root: ET.Element, links: dict[str, ET.Element]) -> list[_UrdfJoint]:
    """Every joint in file order: revolute, continuous or fixed, between links of ``links``."""
    joints = []
    for el in root.findall("joint"):
        name = el.get("name") or "?"
        jtype = el.get("type")
        key = f"joint[{name}]"
        if jtype not in ("revolute", "continuous", "fixed"):
            raise ConfigError(
                file, key, f"unsupported joint type {jtype!r} (revolute, continuous or fixed)"
            )
        par, chi = el.find("parent"), el.find("child")
        # "" for a missing element or attribute: never a link name (a nameless <link> raised above)
        par_link = par.get("link", "") if par is not None else ""
        chi_link = chi.get("link", "") if chi is not None else ""
        if par_link not in links or chi_link not in links:
            raise ConfigError(file, key, "parent and child must name links of this file")
        joints.append(_UrdfJoint(name, jtype, par_link, chi_link, el))
    if not any(jt.type != "fixed" for jt in joints):
        raise ConfigError(file, "joint", "no movable joints")
    return joints


class _Rigid(NamedTuple):
    """Where a link sits on the rigid body it belongs to: the body's link (the child of a
    movable joint, or the root), and the link frame's pose ``R (3, 3), p (3,)`` in the body's."""

    body: str
    R: np.ndarray
    p: np.ndarray


def _rigid_bodies(file: str, joints: list[_UrdfJoint], link_order: list[str]) -> dict[str, _Rigid]:
    """Each link's rigid body: fixed joints weld their child to their parent (chains of them
    composed), so a link hung on a fixed joint (a fingertip link) is part of its parent's body;
    docs/design.md, "Hand and configs"."""
    fixed = {jt.child: jt for jt in joints if jt.type == "fixed"}
    out: dict[str, _Rigid] = {}

    def resolve(name: str, seen: tuple) -> _Rigid:
        if name in out:
            return out[name]
        jt = fixed.get(name)
        if jt is None:
            out[name] = _Rigid(name, np.eye(3), np.zeros(3))
            return out[name]
        if name in seen:
            raise ConfigError(file, f"joint[{jt.name}]", "the fixed joints form a cycle")
        up = resolve(jt.parent, seen + (name,))
        R, p = _origin(file, f"joint[{jt.name}]", jt.element)
        out[name] = _Rigid(up.body, up.R @ R, up.R @ p + up.p)
        return out[name]

    for name in link_order:
        resolve(name, ())
    return out


def _build_tree(
    file: str, joints: list[_UrdfJoint], link_order: list[str]
) -> tuple[list[int], list[int], str]:
    """``(parent, order, root_name)``: each joint's parent joint (-1: the palm), a topological
    order (parents first), and the one root link (the palm); raises unless the joints form a
    tree."""
    child_of = {jt.child: i for i, jt in enumerate(joints)}
    if len(child_of) != len(joints):
        raise ConfigError(file, "joint", "a link is the child of two joints")
    roots = [n for n in link_order if n not in child_of]
    if len(roots) != 1:
        raise ConfigError(file, "link", f"expected one root link (the palm), found {roots}")
    n = len(joints)
    parent = [child_of.get(jt.parent, -1) for jt in joints]
    # topological order (parents first); detect cycles
    order: list[int] = []
    done: set[int] = set()
    for _ in range(n):
        for j in range(n):
            if j not in done and (parent[j] < 0 or parent[j] in done):
                done.add(j)
                order.append(j)
    if len(order) != n:
        raise ConfigError(file, "joint", "the joints do not form a tree")
    return parent, order, roots[0]


def _joint_axis(file: str, key: str, el: ET.Element) -> np.ndarray:
    """The unit joint axis (3,) of ``<axis xyz>`` (default x)."""
    ax_el = el.find("axis")
    ax = np.array(
        _floats(file, key + ".axis.xyz", ax_el.get("xyz"), 3) if ax_el is not None else [1.0, 0, 0]
    )
    if np.linalg.norm(ax) < 1e-12:
        raise ConfigError(file, key + ".axis.xyz", "axis must be non-zero")
    return ax / np.linalg.norm(ax)


def _joint_limits(file: str, key: str, jt: _UrdfJoint) -> tuple[float, float, float, float]:
    """``(lower, upper, effort, velocity)`` of ``<limit>``: position and effort required
    (position open for a continuous joint), velocity infinite by default."""
    lim = jt.element.find("limit")
    if lim is None:
        raise ConfigError(
            file, key + ".limit", "missing <limit> (position and effort limits are required)"
        )
    vals = {}
    for attr, default in (("lower", None), ("upper", None), ("effort", None), ("velocity", "inf")):
        txt = lim.get(attr, default)
        if txt is None and jt.type == "continuous" and attr in ("lower", "upper"):
            txt = "-inf" if attr == "lower" else "inf"
        if txt is None:
            raise ConfigError(file, f"{key}.limit.{attr}", "missing")
        try:
            vals[attr] = float(txt)
        except ValueError:
            raise ConfigError(file, f"{key}.limit.{attr}", f"not a number: {txt!r}") from None
    lower, upper, effort = vals["lower"], vals["upper"], vals["effort"]
    if not lower <= upper:
        raise ConfigError(file, f"{key}.limit", f"lower {lower} > upper {upper}")
    if not effort > 0:
        raise ConfigError(file, f"{key}.limit.effort", f"must be > 0, got {effort}")
    return lower, upper, effort, vals["velocity"]


def _link_inertial(file: str, name: str, link: ET.Element) -> tuple[float, np.ndarray, np.ndarray]:
    """``(mass, com (3,), inertia (3, 3))`` of a moving link's ``<inertial>``: the centre of
    mass in the link frame and the inertia about it in link-frame axes."""
    inel = link.find("inertial")
    lkey = f"link[{name}].inertial"
    if inel is None:
        raise ConfigError(file, lkey, "missing (every moving link needs mass and inertia)")
    Rc, pc = _origin(file, lkey, inel)
    m_el, I_el = inel.find("mass"), inel.find("inertia")
    if m_el is None or I_el is None:
        raise ConfigError(file, lkey, "needs <mass> and <inertia>")
    try:
        mass = float(m_el.get("value", ""))  # missing: ValueError, as any non-number
        I = {k: float(I_el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    except (TypeError, ValueError):
        raise ConfigError(file, lkey, "mass and inertia must be numbers") from None
    if not mass > 0:
        raise ConfigError(file, lkey + ".mass", f"must be > 0, got {mass}")
    Ic = np.array(
        [
            [I["ixx"], I["ixy"], I["ixz"]],
            [I["ixy"], I["iyy"], I["iyz"]],
            [I["ixz"], I["iyz"], I["izz"]],
        ]
    )
    return mass, pc, Rc @ Ic @ Rc.T


def _body_inertial(
    file: str, body: str, links: dict[str, ET.Element], rigid: dict[str, _Rigid]
) -> tuple[float, np.ndarray, np.ndarray]:
    """``(mass, com (3,), inertia (3, 3))`` of a moving body: its link's ``<inertial>`` and
    those of the links welded to it by fixed joints (each optional), combined about the common
    centre of mass (parallel axes), in the body link's frame."""
    parts = [_link_inertial(file, body, links[body])]
    for name, rg in rigid.items():
        if rg.body == body and name != body and links[name].find("inertial") is not None:
            m, c, I = _link_inertial(file, name, links[name])
            parts.append((m, rg.R @ c + rg.p, rg.R @ I @ rg.R.T))
    if len(parts) == 1:  # the link alone: as read, bit for bit
        return parts[0]
    mass = float(sum(m for m, _, _ in parts))
    com = np.sum([m * c for m, c, _ in parts], axis=0) / mass
    inertia = np.sum(
        [I + m * (np.dot(c - com, c - com) * np.eye(3) - np.outer(c - com, c - com))
         for m, c, I in parts],
        axis=0,
    )  # fmt: skip
    return mass, com, inertia


def _link_radius(
    file: str, body: str, links: dict[str, ET.Element], rigid: dict[str, _Rigid], leaf: bool
) -> float:
    """A body's thickness about its axis: over its links' collision ``<box>`` elements, the
    radius of the cross-section of the two smaller half extents (the box seen along its longest
    side), the largest; 0 without boxes. A leaf's plate (its one box, when it has no sphere) is
    its tip, not a link. docs/local_planner.md, "Clearance sample points"."""
    boxes, spheres = [], 0
    for name, rg in rigid.items():
        if rg.body != body:
            continue
        for c in links[name].findall("collision"):
            spheres += c.find("geometry/sphere") is not None
            if (box := c.find("geometry/box")) is not None:
                boxes.append(box)
    if leaf and not spheres:
        return 0.0
    out = 0.0
    for box in boxes:
        h = np.sort(np.array(_floats(file, f"link[{body}].collision.box.size", box.get("size"), 3)))
        out = max(out, 0.5 * math.hypot(h[0], h[1]))
    return out


def _tip_hull(
    file: str, body: str, links: dict[str, ET.Element], rigid: dict[str, _Rigid], tip
) -> np.ndarray:
    """(8, 3) the corners of a round tip's body's largest collision ``<box>`` in the leaf link
    frame (the distal link's box, whose corners may stick out of the sphere); a plate or a body
    without one: its tip's centre, 8 times."""
    if tip.radius <= 0:
        return np.tile(tip.p, (8, 1))
    best, vol = np.tile(tip.p, (8, 1)), 0.0
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    for name, rg in rigid.items():
        if rg.body != body:
            continue
        for c in links[name].findall("collision"):
            if (box := c.find("geometry/box")) is None:
                continue
            key = f"link[{name}].collision"
            size = np.array(_floats(file, key + ".box.size", box.get("size"), 3))
            if np.prod(size) > vol:
                Rb, pb = _origin(file, key, c)
                corners = pb + (signs * size / 2) @ Rb.T
                best, vol = corners @ rg.R.T + rg.p, float(np.prod(size))
    return best


class _Tip(NamedTuple):
    """A finger's contact geometry as read: its frame ``R (3, 3), p (3,)`` in the leaf link's
    frame, the box's full extents ``size (3,)`` (a plate) and the sphere's ``radius`` (0 for
    a plate)."""

    R: np.ndarray
    p: np.ndarray
    size: np.ndarray
    radius: float


def _tip(file: str, body: str, links: dict[str, ET.Element], rigid: dict[str, _Rigid]) -> _Tip:
    """The contact geometry of a finger's last body (its link and the links welded to it): the
    one collision ``<sphere>`` (a round fingertip) if it has one, else its one collision
    ``<box>`` (a plate, contact face +z); docs/design.md, "Hand and configs"."""
    spheres, boxes = [], []
    for name, rg in rigid.items():
        if rg.body != body:
            continue
        for c in links[name].findall("collision"):
            key = f"link[{name}].collision"
            if (sph := c.find("geometry/sphere")) is not None:
                spheres.append((key, rg, c, sph))
            elif (box := c.find("geometry/box")) is not None:
                boxes.append((key, rg, c, box))
    if len(spheres) > 1 or (not spheres and len(boxes) != 1):
        raise ConfigError(
            file,
            f"link[{body}].collision",
            "a finger's last link (with the links fixed to it) must carry one collision "
            f"<sphere> (a round tip) or else one collision <box> (a plate), found {len(spheres)} spheres "
            f"and {len(boxes)} boxes",
        )
    key, rg, collision, geom = spheres[0] if spheres else boxes[0]
    Rb, pb = _origin(file, key, collision)
    R, p = rg.R @ Rb, rg.R @ pb + rg.p
    if spheres:
        r = _floats(file, key + ".sphere.radius", geom.get("radius"), 1)[0]
        if not r > 0:
            raise ConfigError(file, key + ".sphere.radius", f"must be > 0, got {r}")
        return _Tip(R, p, np.array([2 * r, 2 * r, 2 * r]), r)
    size = np.array(_floats(file, key + ".box.size", geom.get("size"), 3))
    if not np.all(size > 0):
        raise ConfigError(file, key + ".box.size", f"must be > 0, got {size.tolist()}")
    return _Tip(R, p, size, 0.0)


def _fingers(parent: list[int], leaves: list[int]) -> tuple[tuple[int, ...], ...]:
    """Each leaf's chain of joints, root to leaf."""
    finger_joints = []
    for j in leaves:
        chain = []
        k = j
        while k >= 0:
            chain.append(k)
            k = parent[k]
        finger_joints.append(tuple(reversed(chain)))
    return tuple(finger_joints)


def load_hand(path: str | Path) -> HandModel:
    """Parse a URDF into a :class:`HandModel`; raises :class:`ConfigError` naming file and element.

    Host-side (numpy and Python; not traceable). Steps: parse the file, read links and joints,
    weld the links of fixed joints to their parents (:func:`_rigid_bodies`), build the tree of
    the movable joints (parents, order, palm), each joint's origin, axis and limits and its
    body's inertial, then the fingers (leaf bodies, in file order) and their contact geometry:
    a plate or a round tip (:func:`_tip`; docs/design.md, "Hand and configs").
    """
    path = Path(path)
    file = str(path)
    root = _parse_urdf(path)
    links, link_order = _read_links(file, root)
    every = _read_joints(file, root, links)
    rigid = _rigid_bodies(file, every, link_order)
    # the movable joints, each hung on its parent link's body (the origin composed with where
    # that link sits on the body)
    joints = [jt._replace(parent=rigid[jt.parent].body) for jt in every if jt.type != "fixed"]
    bodies = [name for name in link_order if rigid[name].body == name]
    parent, order, root_name = _build_tree(file, joints, bodies)

    n = len(joints)
    origin_R = np.zeros((n, 3, 3))
    origin_p = np.zeros((n, 3))
    axis = np.zeros((n, 3))
    lower, upper, effort, velocity = (np.zeros(n) for _ in range(4))
    mass = np.zeros(n)
    com = np.zeros((n, 3))
    inertia = np.zeros((n, 3, 3))
    movable = [jt for jt in every if jt.type != "fixed"]
    for j, jt in enumerate(joints):
        key = f"joint[{jt.name}]"
        R, p = _origin(file, key, jt.element)
        on = rigid[movable[j].parent]
        origin_R[j], origin_p[j] = on.R @ R, on.R @ p + on.p
        axis[j] = _joint_axis(file, key, jt.element)
        lower[j], upper[j], effort[j], velocity[j] = _joint_limits(file, key, jt)
        mass[j], com[j], inertia[j] = _body_inertial(file, jt.child, links, rigid)

    has_child = {parent[j] for j in range(n) if parent[j] >= 0}
    leaves = [j for j in range(n) if j not in has_child]
    leaves.sort(key=lambda j: link_order.index(joints[j].child))
    tips = [_tip(file, joints[j].child, links, rigid) for j in leaves]
    leaf_bodies = {joints[j].child for j in leaves}

    return HandModel(
        origin_R=origin_R,
        origin_p=origin_p,
        axis=axis,
        lower=lower,
        upper=upper,
        effort=effort,
        velocity=velocity,
        mass=mass,
        com=com,
        inertia=inertia,
        plate_R=np.stack([t.R for t in tips]),
        plate_p=np.stack([t.p for t in tips]),
        plate_size=np.stack([t.size for t in tips]),
        tip_radius=np.array([t.radius for t in tips]),
        tip_cap=np.array([math.pi / 2 if t.radius > 0 else 0.0 for t in tips]),
        tip_hull=np.stack(
            [
                _tip_hull(file, joints[j].child, links, rigid, t)
                for j, t in zip(leaves, tips, strict=True)
            ]
        ),
        link_radius=np.array(
            [_link_radius(file, jt.child, links, rigid, jt.child in leaf_bodies) for jt in joints]
        ),
        parent=tuple(parent),
        order=tuple(order),
        finger_joints=_fingers(parent, leaves),
        leaf=tuple(leaves),
        round_tips=tuple(t.radius > 0 for t in tips),
        joint_names=tuple(jt.name for jt in joints),
        link_names=tuple(jt.child for jt in joints),
        root_name=root_name,
        urdf_path=str(path.resolve()),
    )


def with_hand_settings(model: HandModel, effort=None, tip_axis=None, tip_cap_deg=None) -> HandModel:
    """The model with a config's ``[hand]`` settings (host-side): ``effort`` (a number or (J,))
    replaces the URDF's torque limits; ``tip_axis`` (3,) (leaf link frame) and ``tip_cap_deg``
    set every round tip's usable cap, its centre direction and half-angle (docs/design.md,
    "Round fingertips"); None keeps what the URDF gives (its sphere's collision frame +z, 90
    deg). Plates are unchanged by the tip settings."""
    changes: dict[str, Any] = {}
    if effort is not None:
        changes["effort"] = np.broadcast_to(np.asarray(effort, float), model.effort.shape).copy()
    sphere = np.asarray(model.round_tips, bool)
    if tip_axis is not None and sphere.any():
        R = np.array(model.plate_R, float)
        z = np.asarray(tip_axis, float) / np.linalg.norm(tip_axis)
        R[sphere] = _frame_with_z(z)
        changes["plate_R"] = R
    if tip_cap_deg is not None and sphere.any():
        changes["tip_cap"] = np.where(sphere, math.radians(tip_cap_deg), 0.0)
    return dataclasses.replace(model, **changes) if changes else model


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose third column is the unit ``z``: x the leaf frame's x (or y, if x
    is nearly along z) made orthogonal to it."""
    e = np.eye(3)[0] if abs(z[0]) < 0.9 else np.eye(3)[1]
    x = e - np.dot(e, z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def visual_boxes(
    urdf_xml: str, link_names, file: str = "<urdf>"
) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """The visual ``<box>`` elements of the named links (host-side; what a viewer draws, no part
    of the model's kinematics or dynamics).

    ``link_names`` gives each link its index (``HandModel.link_names``: link ``j`` moves with
    joint ``j``); links it does not name are passed over, and so are visuals of other shapes.
    Returns, in file order, ``(link index, R (3, 3), p (3,), half sizes (3,))`` per box: the box
    frame in its link frame (the visual's ``<origin>``) and half its ``size``. Raises
    :class:`ConfigError` naming ``file`` and the element, as :func:`load_hand` does.
    """
    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError as e:
        raise ConfigError(file, "", f"malformed URDF XML: {e}") from None
    index = {name: j for j, name in enumerate(link_names)}
    out = []
    for link in root.findall("link"):
        j = index.get(link.get("name"))
        if j is None:
            continue
        for vis in link.findall("visual"):
            box = vis.find("geometry/box")
            if box is None:
                continue
            key = f"link[{link.get('name')}].visual"
            R, p = _origin(file, key, vis)
            size = np.array(_floats(file, key + ".box.size", box.get("size"), 3))
            if not np.all(size > 0):
                raise ConfigError(file, key + ".box.size", f"must be > 0, got {size.tolist()}")
            out.append((j, R, p, size / 2))
    return out


# ----------------------------------------------------------------------------- kinematics


def _skew(axis: jnp.ndarray) -> jnp.ndarray:
    """``[axis]x``, the cross-product matrix: (..., 3) -> (..., 3, 3)."""
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([o, -z, y, z, o, -x, -y, x, o], axis=-1).reshape(*x.shape, 3, 3)


def _levels(model: HandModel) -> tuple:
    """The joints by depth in the kinematic tree (host-side, static): a tuple of (joints,
    parents' positions in the level above or None at the palm) per depth, and the permutation
    that takes the levels' concatenation back to joint order."""
    depth = [0] * model.n_joints
    for j in model.order:
        par = model.parent[j]
        depth[j] = 0 if par < 0 else depth[par] + 1
    levels, pos = [], {}
    for d in range(max(depth, default=-1) + 1):
        joints = [j for j in range(model.n_joints) if depth[j] == d]
        for i, j in enumerate(joints):
            pos[j] = i
        parents = None if d == 0 else tuple(pos[model.parent[j]] for j in joints)
        levels.append((tuple(joints), parents))
    flat = [j for joints, _ in levels for j in joints]
    perm = tuple(int(i) for i in np.argsort(flat))
    return tuple(levels), perm


@jax.jit
def forward_kinematics(model: HandModel, q: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Link frames in {U}. q (J,) -> R (J, 3, 3), p (J, 3): link ``j``'s frame (origin at joint j).

    Level by level of the kinematic tree, all joints of one depth at once (docs/kernels.md,
    "Forward kinematics"). Jitted at its own boundary (inlined when called from jitted code).
    """
    dt = q.dtype
    oR = jnp.asarray(model.origin_R, dt)
    op = jnp.asarray(model.origin_p, dt)
    ax = jnp.asarray(model.axis, dt)
    levels, perm = _levels(model)
    # each joint's frame in its parent's, oR Rodrigues(ax, q) = oR + sin q (oR K) + (1 - cos q)
    # (oR K K), K = [ax]x: the (sin, 1 - cos) pairs contracted with the two constant matrices as
    # a product, not broadcast sums (docs/kernels.md, "Forward kinematics")
    K = _skew(ax)
    oRK = oR @ K
    terms = jnp.stack([oRK, oRK @ K], axis=1).reshape(-1, 2, 9)  # (J, 2, 9), constant in q
    sc = jnp.stack([jnp.sin(q), 1 - jnp.cos(q)], axis=-1)  # (J, 2)
    local = oR + jnp.einsum("jk,jkm->jm", sc, terms).reshape(-1, 3, 3)  # (J, 3, 3)
    Rs: list[Any] = []
    ps: list[Any] = []
    for joints, parents in levels:
        Rj, pj = take_rows(local, joints), take_rows(op, joints)
        if parents is not None:
            Rp, pp = take_rows(Rs[-1], parents), take_rows(ps[-1], parents)
            Rj, pj = Rp @ Rj, (Rp @ pj[..., None])[..., 0] + pp
        Rs.append(Rj)
        ps.append(pj)
    J, L = len(perm), len(levels)
    if J % L == 0 and perm == tuple(np.arange(J).reshape(L, J // L).T.ravel()):
        # equal levels, joints numbered chain by chain (the usual hand): a transpose, no gather
        R = jnp.swapaxes(jnp.stack(Rs), 0, 1).reshape(J, 3, 3)
        return R, jnp.swapaxes(jnp.stack(ps), 0, 1).reshape(J, 3)
    R, p = jnp.concatenate(Rs), jnp.concatenate(ps)
    if perm != tuple(range(J)):
        R, p = R[np.asarray(perm)], p[np.asarray(perm)]
    return R, p


def joint_axes_world(model: HandModel, R: jnp.ndarray) -> jnp.ndarray:
    """Joint axes in {U} from link rotations: (J, 3, 3) -> (J, 3)."""
    return jnp.einsum("jab,jb->ja", R, jnp.asarray(model.axis, R.dtype))


@jax.jit
def point_jacobian(model: HandModel, q: jnp.ndarray, link, point: jnp.ndarray) -> jnp.ndarray:
    """Linear-velocity Jacobian (3, J) of the material point of ``link`` at ``point`` ({U}, (3,)).

    d/dt point = J @ q_dot, with columns of joints not moving ``link`` zero. ``link`` may be traced.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    R, p = forward_kinematics(model, q)
    return point_jacobian_from_frames(model, R, p, link, point)


def point_jacobian_from_frames(model, R, p, link, point):
    """As :func:`point_jacobian` with the link frames (R (J,3,3), p (J,3)) already computed."""
    a = joint_axes_world(model, R)  # (J, 3)
    cols = jnp.cross(a, point[None, :] - p)  # (J, 3)
    anc = jnp.asarray(model.ancestors())[link]  # (J,)
    return jnp.where(anc[:, None], cols, 0).T


def angular_jacobian_from_frames(model, R, link):
    """Angular-velocity Jacobian (3, J) of ``link``."""
    a = joint_axes_world(model, R)
    anc = jnp.asarray(model.ancestors())[link]
    return jnp.where(anc[:, None], a, 0).T


@jax.jit
def plate_frames(model: HandModel, R: jnp.ndarray, p: jnp.ndarray):
    """Plate (collision box) frames in {U}: (F, 3, 3) rotations and (F, 3) contact-face centres.

    The face centre is the box centre moved by half the thickness along the box +z axis; the
    face normal (column 2 of the rotation) points out of the plate toward the object.

    Jitted at its own boundary (inlined when called from jitted code).
    """
    Rb, centre = plate_boxes(model, R, p)
    half = jnp.asarray(model.plate_size, R.dtype) / 2
    face = centre + Rb[:, :, 2] * half[:, 2:3]
    return Rb, face


def plate_boxes(model: HandModel, R: jnp.ndarray, p: jnp.ndarray):
    """The plates' boxes in {U} at link frames R (J, 3, 3), p (J, 3): (F, 3, 3) rotations and
    (F, 3) box centres (half extents ``model.plate_size / 2``). Traceable, for jitted callers
    (:func:`plate_frames`, the local planner's plate-to-plate clearance)."""
    dt = R.dtype
    Rl, pl = take_rows(R, tuple(model.leaf)), take_rows(p, tuple(model.leaf))
    Rb = jnp.einsum("fab,fbc->fac", Rl, jnp.asarray(model.plate_R, dt))
    return Rb, pl + jnp.einsum("fab,fb->fa", Rl, jnp.asarray(model.plate_p, dt))


def com_positions(model: HandModel, R: jnp.ndarray, p: jnp.ndarray) -> jnp.ndarray:
    """Link centres of mass in {U}: (J, 3)."""
    return p + jnp.einsum("jab,jb->ja", R, jnp.asarray(model.com, R.dtype))


def plate_half_size(model: HandModel, margin=0.0, dtype=None):
    """(F, 2) the usable half extents (u, v) of each fingertip's contact region: a plate's half
    box extents, a round tip's cap as arc length (radius times the cap's half-angle; docs/design.md,
    "Round fingertips"), less ``margin`` (``contact.plate_margin``, a float or a traced scalar).
    A contact at plate coordinates uv is inside when ``|uv| <= plate_half_size`` on both axes.
    numpy float64 when ``dtype`` is None (host code), else a jnp array computed in ``dtype``."""
    xp, dt = (np, np.float64) if dtype is None else (jnp, dtype)
    half = xp.asarray(model.plate_size, dt)[:, :2] / 2
    if any(model.round_tips):
        cap = xp.asarray(model.tip_radius, dt) * xp.asarray(model.tip_cap, dt)
        half = xp.where(np.asarray(model.round_tips)[:, None], cap[:, None], half)
    return half - margin
