"""Test oracles shared by the kinematics, dynamics, statics and local-planner tests: Pinocchio
loaded from the same URDF (joints mapped to our file order by name; the one Pinocchio oracle of
the tests), a random branching URDF tree, and the nearest point of an ellipsoid by direct
distance minimisation (scipy)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares, root

from jaxmanip.kernels.hand import rpy_matrix


class PinOracle:
    """Pinocchio model of the same URDF, with our joint order mapped to Pinocchio's by name."""

    def __init__(self, hm, urdf_path=None, gravity=None):
        """``hm``: our HandModel; ``urdf_path``: its URDF (default ``hm.urdf_path``);
        ``gravity`` (3,): Pinocchio's gravity vector (default Pinocchio's, (0, 0, -9.81))."""
        self.hm = hm
        self.pm = pin.buildModelFromUrdf(str(hm.urdf_path if urdf_path is None else urdf_path))
        pm = self.pm
        if gravity is not None:
            pm.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
        assert pm.njoints - 1 == hm.n_joints  # joint 0 is Pinocchio's "universe"
        self.jid = [pm.getJointId(name) for name in hm.joint_names]
        assert all(0 < j < pm.njoints for j in self.jid)
        assert all(pm.nqs[j] == 1 and pm.nvs[j] == 1 for j in self.jid)  # revolute joints only
        self.iq = np.array([pm.idx_qs[j] for j in self.jid])
        self.iv = np.array([pm.idx_vs[j] for j in self.jid])
        assert sorted(self.iq) == list(range(pm.nq)) and sorted(self.iv) == list(range(pm.nv))
        self.body = [pm.getFrameId(name, pin.BODY) for name in hm.link_names]
        self.data = pm.createData()

    def q(self, q):
        """Our q (J,) -> Pinocchio's configuration vector."""
        out = np.zeros(self.pm.nq)
        out[self.iq] = np.asarray(q)
        return out

    def v(self, v):
        out = np.zeros(self.pm.nv)
        out[self.iv] = np.asarray(v)
        return out

    def cols(self, Jpin):
        """Pinocchio Jacobian (rows, nv) -> our joint order (rows, J)."""
        return np.asarray(Jpin)[:, self.iv]

    def kinematics(self, q):
        pin.computeJointJacobians(self.pm, self.data, self.q(q))  # also runs forward kinematics
        pin.updateFramePlacements(self.pm, self.data)
        return self.data

    def ours(self, tau):
        """Pinocchio v-ordered vector -> our joint order."""
        return np.asarray(tau)[self.iv]

    def ours2(self, M):
        return np.asarray(M)[np.ix_(self.iv, self.iv)]

    def set_gravity(self, g):
        self.pm.gravity = pin.Motion(np.asarray(g, float), np.zeros(3))

    def crba(self, q):
        M = pin.crba(self.pm, self.data, self.q(q))
        return self.ours2(np.triu(M) + np.triu(M, 1).T)  # Pinocchio fills the upper triangle

    def rnea(self, q, v, a):
        """Inverse dynamics tau (J,) = M(q) a + C(q, v) v + g(q), our joint order."""
        return self.ours(pin.rnea(self.pm, self.data, self.q(q), self.v(v), self.v(a)))

    def gravity_torques(self, q):
        """g(q) (J,), our joint order."""
        return self.ours(pin.computeGeneralizedGravity(self.pm, self.data, self.q(q)))

    # -- the plates (the leaf links' collision boxes) and contacts on them -------------------

    def leaf_poses(self, q):
        """(F, 3, 3), (F, 3): the leaf (plate) link frames in {U}."""
        pin.forwardKinematics(self.pm, self.data, self.q(q))
        jids = [self.jid[leaf] for leaf in self.hm.leaf]
        Rs = np.stack([self.data.oMi[j].rotation for j in jids])
        ps = np.stack([self.data.oMi[j].translation for j in jids])
        return Rs, ps

    @property
    def half(self):
        """(F, 3) the plate boxes' half sizes."""
        return np.asarray(self.hm.plate_size) / 2

    def plates(self, q):
        """Plate frames (F, 3, 3) (z out of the face, into the object) and face centres (F, 3)."""
        Rl, pl = self.leaf_poses(q)
        Rb = Rl @ np.asarray(self.hm.plate_R)
        face = pl + np.einsum("fab,fb->fa", Rl, np.asarray(self.hm.plate_p))
        return Rb, face + Rb[:, :, 2] * self.half[:, 2:3]

    def link_poses(self, q):
        """(J, 3, 3), (J, 3): every link's frame in {U} (link k is the child of joint k)."""
        pin.forwardKinematics(self.pm, self.data, self.q(q))
        Rs = np.stack([self.data.oMi[j].rotation for j in self.jid])
        ps = np.stack([self.data.oMi[j].translation for j in self.jid])
        return Rs, ps

    def point_jacobians(self, q, points):
        """(F, 3, J) linear Jacobians (our joint order) of each leaf's material point at
        points[i]: Pinocchio's joint Jacobian (LOCAL_WORLD_ALIGNED) shifted to the point."""
        pin.computeJointJacobians(self.pm, self.data, self.q(q))  # also runs forward kinematics
        out = []
        for i, leaf in enumerate(self.hm.leaf):
            j = self.jid[leaf]
            Jw = pin.getJointJacobian(self.pm, self.data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            r = np.asarray(points[i]) - self.data.oMi[j].translation
            out.append(self.cols(Jw[:3] - np.cross(r, Jw[3:].T).T))
        return np.stack(out)

    def contact_torque(self, q, points, forces):
        """sum_i J_i(c_i)^T f_i (J,), our joint order: the torques that carry the contact forces
        ``forces`` (F, 3) (on the fingers' plates, in {U}) at ``points`` (F, 3)."""
        return np.einsum("faj,fa->j", self.point_jacobians(q, points), np.asarray(forces))

    def static_torques(self, q, points, forces):
        """g(q) + sum_i J_i(c_i)^T f_i (J,): the torques of a posture held at rest."""
        return self.gravity_torques(q) + self.contact_torque(q, points, forces)

    # -- bodies and frames by name (the fixed joints Pinocchio merges) -----------------------

    def body_inertial(self, j):
        """(mass, com (3,), inertia about the com (3, 3)) of our moving body ``j`` (the child
        of joint j, with every link a fixed joint welds to it), in its joint frame: Pinocchio's
        merged ``Inertia`` of that joint."""
        I = self.pm.inertias[self.jid[j]]
        return float(I.mass), np.array(I.lever), np.array(I.inertia)

    def frame_poses(self, names, q):
        """(K, 3, 3), (K, 3): the placements in {U} of the named frames (links, also those
        Pinocchio keeps as frames of fixed joints) at our q."""
        pin.framesForwardKinematics(self.pm, self.data, self.q(q))
        ids = [self.pm.getFrameId(name) for name in names]
        assert all(i < self.pm.nframes for i in ids), names
        Rs = np.stack([self.data.oMf[i].rotation for i in ids])
        ps = np.stack([self.data.oMf[i].translation for i in ids])
        return Rs, ps


def random_tree_urdf(seed: int) -> str:
    """A random branching revolute tree (4 leaves with plates), links and joints shuffled in the file."""
    rng = np.random.default_rng(seed)
    parent = {"a1": "palm", "a2": "a1", "a3": "a2", "b3": "a2", "b4": "b3", "c1": "palm"}
    parent |= {"c2": "c1", "d1": "palm"}
    leaves = {"a3", "b4", "c2", "d1"}

    def vec(x):
        return " ".join(repr(float(v)) for v in x)

    def origin(scale):
        return f'<origin xyz="{vec(rng.uniform(-scale, scale, 3))}" rpy="{vec(rng.uniform(-math.pi, math.pi, 3))}"/>'

    links = ['<link name="palm"/>']
    for name in parent:
        d = rng.uniform(0.02, 0.2, 3)  # a box's inertia, then a random rotation: off-diagonal terms
        m = float(rng.uniform(0.1, 1.0))
        Q = rpy_matrix(rng.uniform(-math.pi, math.pi, 3))
        Ib = Q @ np.diag(m / 12 * (d @ d - d * d)) @ Q.T  # Ixx = m/12 (dy^2+dz^2)
        I = dict(ixx=Ib[0, 0], ixy=Ib[0, 1], ixz=Ib[0, 2], iyy=Ib[1, 1], iyz=Ib[1, 2], izz=Ib[2, 2])
        inertia = " ".join(f'{k}="{float(v)!r}"' for k, v in I.items())
        body = f'<inertial>{origin(0.1)}<mass value="{m!r}"/><inertia {inertia}/></inertial>'
        if name in leaves:
            size = vec(rng.uniform(0.01, 0.2, 3))
            body += f'<collision>{origin(0.1)}<geometry><box size="{size}"/></geometry></collision>'
        links.append(f'<link name="{name}">{body}</link>')
    joints = []
    for name, par in parent.items():
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        lim = '<limit lower="-3" upper="3" effort="2" velocity="5"/>'
        joints.append(
            f'<joint name="j_{name}" type="revolute"><parent link="{par}"/><child link="{name}"/>'
            f'{origin(0.15)}<axis xyz="{vec(ax)}"/>{lim}</joint>'
        )
    elems = links + joints
    rng.shuffle(elems)
    return '<?xml version="1.0"?>\n<robot name="tree">\n' + "\n".join(elems) + "\n</robot>\n"


# ----------------------------------------------------------------------------- ellipsoid

# unit directions on a (azimuth, elevation) grid: the global search's candidates
_AZ, _EL = np.meshgrid(
    np.linspace(-np.pi, np.pi, 181), np.linspace(-np.pi / 2, np.pi / 2, 91), indexing="ij"
)
_UNIT = np.stack(
    [np.cos(_EL) * np.cos(_AZ), np.cos(_EL) * np.sin(_AZ), np.sin(_EL)], axis=-1
).reshape(-1, 3)


def nearest_on_ellipsoid(radii, y, R=None, x=None, starts=3):
    """``(point (3,), distance)``: the point of the ellipsoid's surface nearest ``y`` (3,) and
    its distance, by direct minimisation of the distance over the surface posed at
    ``(x, R)`` (default the object frame): the parametric surface ``(a cos el cos az,
    b cos el sin az, c sin el)`` on a 181 x 91 grid, then from each of the ``starts`` nearest
    grid points a local refinement in a chart of the unit sphere (``s`` normalised, the surface
    ``x + R diag(radii) s``, no pole singularity): scipy's Levenberg-Marquardt on the residual,
    polished by a root of its gradient (the stationarity of the squared distance, to rounding).
    Independent of the Lagrange-multiplier Newton of ``ellipsoid.closest_point``; for ``y``
    outside (or on) the surface, where the minimum is unique and well conditioned."""
    radii, y = np.asarray(radii, float), np.asarray(y, float)
    R = np.eye(3) if R is None else np.asarray(R, float)
    x = np.zeros(3) if x is None else np.asarray(x, float)
    d2 = np.sum((x + (_UNIT * radii) @ R.T - y) ** 2, axis=-1)
    best = None
    for i in np.argsort(d2)[:starts]:
        s = _UNIT[i]
        for _ in range(2):  # re-centre the chart once at the first solution
            s = _refine(radii, y, R, x, s)
        p = x + R @ (radii * s)
        dist = float(np.linalg.norm(p - y))
        if best is None or dist < best[1]:
            best = (p, dist)
    return best


def _refine(radii, y, R, x, s0):
    """The unit ``s`` near ``s0`` minimising ``|x + R diag(radii) s - y|`` (a chart
    ``s0 + T a`` normalised, ``T`` a tangent basis at ``s0``)."""
    t1 = np.cross(s0, [1.0, 0.0, 0.0] if abs(s0[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    T = np.stack([t1, np.cross(s0, t1)], axis=1)

    def unit(a):
        s = s0 + T @ a
        return s / np.linalg.norm(s)

    def res(a):
        return x + R @ (radii * unit(a)) - y

    def jac(a):
        s = s0 + T @ a
        ns = np.linalg.norm(s)
        return R @ (radii[:, None] * (((np.eye(3) - np.outer(s, s) / ns**2) / ns) @ T))

    sol = least_squares(res, np.zeros(2), jac=jac, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    sol = root(lambda a: jac(a).T @ res(a), sol.x, method="hybr", options={"xtol": 1e-15})
    return unit(sol.x)
