"""The URDF's parts, read on the host: links, joints (fixed ones welding a link to its parent),
origins, axes, limits, inertials, a finger's tip (a plate's box or a round tip's sphere), link
thickness, visual boxes. Errors are :class:`ConfigError` naming the file and the element.
:func:`jaxmanip.kernels.hand.load_hand` assembles them into a ``HandModel`` (docs/design.md,
"Hand model and configs", "Round fingertips").
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ConfigError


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
