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
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError
from ._pytree import pytree_dataclass, static
from .linalg import take_rows
from .urdf import (  # noqa: F401 - rpy_matrix and visual_boxes: re-exported
    _body_inertial,
    _build_tree,
    _fingers,
    _joint_axis,
    _joint_limits,
    _link_radius,
    _origin,
    _parse_urdf,
    _read_joints,
    _read_links,
    _rigid_bodies,
    _tip,
    _tip_hull,
    rpy_matrix,
    visual_boxes,
)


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


# ----------------------------------------------------------------------------- the model (host)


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

    movable = [jt for jt in every if jt.type != "fixed"]
    arrays = _joint_arrays(file, joints, movable, links, rigid)
    n = len(joints)
    has_child = {parent[j] for j in range(n) if parent[j] >= 0}
    leaves = [j for j in range(n) if j not in has_child]
    leaves.sort(key=lambda j: link_order.index(joints[j].child))
    tips = [_tip(file, joints[j].child, links, rigid) for j in leaves]
    leaf_bodies = {joints[j].child for j in leaves}

    return HandModel(
        **arrays,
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


def _joint_arrays(file, joints, movable, links, rigid) -> dict[str, np.ndarray]:
    """The per-joint arrays of a :class:`HandModel` (origins on the parent's body, axes, limits,
    the child body's inertial), in joint order: ``joints`` the movable joints hung on bodies,
    ``movable`` the same as read (their parent links)."""
    n = len(joints)
    out: dict[str, np.ndarray] = {k: np.zeros((n, 3, 3)) for k in ("origin_R", "inertia")}
    out.update({k: np.zeros((n, 3)) for k in ("origin_p", "axis", "com")})
    out.update({k: np.zeros(n) for k in ("lower", "upper", "effort", "velocity", "mass")})
    for j, jt in enumerate(joints):
        key = f"joint[{jt.name}]"
        R, p = _origin(file, key, jt.element)
        on = rigid[movable[j].parent]
        out["origin_R"][j], out["origin_p"][j] = on.R @ R, on.R @ p + on.p
        out["axis"][j] = _joint_axis(file, key, jt.element)
        lim = _joint_limits(file, key, jt)
        out["lower"][j], out["upper"][j], out["effort"][j], out["velocity"][j] = lim
        out["mass"][j], out["com"][j], out["inertia"][j] = _body_inertial(
            file, jt.child, links, rigid
        )
    return out


def hand_settings(cfg, model: HandModel) -> HandModel:
    """The URDF's model with a config's ``[hand]`` settings (:func:`with_hand_settings`), its
    bad values refused naming the key (``ConfigError``). Host-side."""
    h = cfg.hand
    if h.tip_axis is not None and not any(model.round_tips):
        raise ConfigError(cfg.path, "hand.tip_axis", "this hand has no round fingertips")
    if h.tip_axis is not None and math.hypot(*h.tip_axis) < 1e-9:
        raise ConfigError(cfg.path, "hand.tip_axis", "must be non-zero")
    return with_hand_settings(model, h.effort, h.tip_axis, h.tip_cap_deg)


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
