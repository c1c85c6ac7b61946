"""The MuJoCo model of a plan's hand and object (host only; needs the ``sim`` extra).

:func:`build_model` builds it from the plan's own model (``meta.model``: the hand's URDF text,
the object's radii and mass, friction, gravity) in named steps: the URDF and the solver options
(:func:`_load_spec`), the plates (:func:`_configure_plates`), the object (:func:`_add_object`),
the actuators (:func:`_add_actuators`), and after compiling the gains (:func:`_set_gains`). The
controller and the contact model: docs/replay.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import JaxmanipError
from ..io.plan import ModelMeta, Plan
from .perturbation import NOMINAL, Perturbation


def require_mujoco():
    """The ``mujoco`` module; a JaxmanipError naming the ``sim`` extra when it is missing."""
    try:
        import mujoco
    except ImportError:
        raise JaxmanipError(
            "replay needs MuJoCo: pip install 'jaxmanip[sim]' (or pip install mujoco)"
        ) from None
    return mujoco


@dataclasses.dataclass
class SimModel:
    """The compiled MuJoCo model and the indices replay needs (F fingers, J joints)."""

    m: Any  # mujoco.MjModel (mujoco ships no type information)
    plate_geom: np.ndarray  # (F,) geom ids of the plates, in finger order
    finger_body: np.ndarray  # (F,) body ids of the plates' links
    object_body: int
    object_geom: int
    hand_qpos: np.ndarray  # (J,) qpos addresses of the hand joints, in the plan's joint order
    hand_dof: np.ndarray  # (J,) dof addresses
    object_qpos: int  # free joint: pos (3), quat w x y z (4)
    object_dof: int  # free joint: v (3, world), omega (3, body frame)
    effort: np.ndarray  # (J,)
    kp: np.ndarray  # (J,)
    kd: np.ndarray  # (J,)
    radii: np.ndarray  # (3,) simulated semi-axes
    mass: float
    mu: float
    exponent: float = 2.0  # the object's (2: an ellipsoid)


def _inertia64(radii: np.ndarray, mass: float, exponent: float = 2.0) -> np.ndarray:
    """(3, 3) :func:`jaxmanip.kernels.shape.inertia` of the object in float64 whatever the
    process's x64 setting, back as numpy."""
    import jax
    import jax.numpy as jnp

    from ..kernels import shape

    with jax.enable_x64(True):
        obj = shape.ObjectShape(jnp.asarray(radii, jnp.float64), float(exponent))
        return np.asarray(shape.inertia(obj, mass))


def _geometry64(name: str, *args) -> np.ndarray:
    """``jaxmanip.kernels.geometry.<name>(*args)`` on host arrays, in float64 whatever the process's x64
    setting (as check_plan does), back as numpy."""
    import jax

    from ..kernels import geometry

    with jax.enable_x64(True):
        return np.asarray(getattr(geometry, name)(*(np.asarray(a, np.float64) for a in args)))


def build_model(plan: Plan, settings, perturbation: Perturbation = NOMINAL) -> SimModel:
    """The MuJoCo model of the plan's hand and object under ``perturbation``."""
    mujoco = require_mujoco()
    from ..io.planfile import plan_model

    _, hand = plan_model(plan)
    mm = plan.meta.model
    radii = np.asarray(mm.object_radii, float) * perturbation.radii
    mass = float(mm.object_mass) * perturbation.mass
    mu = float(mm.friction) * perturbation.friction
    s = settings
    spec = _load_spec(mujoco, mm, s)
    _weld_inertials(spec, hand)
    contact = {
        "solref": [s.solref_timeconst, 1.0],
        "solimp": [s.solimp_dmin, s.solimp_dmax, s.solimp_width, 0.5, 2.0],
    }
    leaf_names = [hand.link_names[k] for k in hand.leaf]
    _configure_plates(spec, leaf_names, hand.round_tips, mu, contact)
    _add_object(mujoco, spec, (radii, float(mm.object_exponent)), mass, mu, contact)
    _add_actuators(mujoco, spec, hand.joint_names)
    m = spec.compile()

    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in hand.joint_names]
    hand_qpos = np.asarray([m.jnt_qposadr[j] for j in jid])
    hand_dof = np.asarray([m.jnt_dofadr[j] for j in jid])
    kp, kd = _set_gains(mujoco, m, hand_qpos, hand_dof, plan.samples.q[0], s.kp)
    obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    ojnt = m.body_jntadr[obj_body]
    return SimModel(
        m=m,
        plate_geom=np.asarray(
            [
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"plate{k}")
                for k in range(len(leaf_names))
            ]
        ),
        finger_body=np.asarray(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in leaf_names]
        ),
        object_body=obj_body,
        object_geom=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object_geom"),
        hand_qpos=hand_qpos,
        hand_dof=hand_dof,
        object_qpos=int(m.jnt_qposadr[ojnt]),
        object_dof=int(m.jnt_dofadr[ojnt]),
        effort=np.asarray(hand.effort, float),
        kp=kp,
        kd=kd,
        radii=radii,
        mass=mass,
        mu=mu,
        exponent=float(mm.object_exponent),
    )


def _load_spec(mujoco, mm: ModelMeta, s):
    """The MjSpec of the plan's URDF (``mm``: the plan's ``meta.model``) with the ``[replay]``
    solver options ``s``: timestep, implicitfast, elliptic cones, tolerances, gravity; the
    joints without the damping and friction a URDF's ``<dynamics>`` may state (the planned
    dynamics, eq. 11, have none)."""
    try:
        spec = mujoco.MjSpec.from_string(mm.urdf_xml)
    except Exception as e:  # noqa: BLE001 - MuJoCo raises plain ValueError/Exception
        raise JaxmanipError(f"replay: MuJoCo cannot load the plan's URDF: {e}") from None
    spec.option.timestep = s.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = s.impratio
    spec.option.tolerance = s.solver_tolerance
    spec.option.iterations = s.solver_iterations
    spec.option.ccd_tolerance = s.ccd_tolerance
    spec.option.gravity = np.asarray(mm.gravity, float)
    for j in spec.joints:  # eq. 11 has no joint friction: a URDF's <dynamics> is not simulated
        j.damping = np.zeros_like(np.asarray(j.damping, float))
        j.frictionloss, j.armature = 0.0, 0.0
    return spec


def _weld_inertials(spec, hand) -> None:
    """A hand with fixed joints (links welded to their parents, as a fingertip link is): every
    moving body gets the planner's inertial (its links combined, ``hand.mass``, ``com``,
    ``inertia``) and the welded links a negligible one (1e-9 kg), which MuJoCo's ``fusestatic``
    folds into their parents; the dynamics simulated are then the planned ones (MuJoCo would
    refuse some URDF link inertias alone: the Allegro's distal links break A + B >= C; docs/replay.md,
    "Round fingertips"). A hand without fixed joints is left as MuJoCo reads it."""
    moving = {name: j for j, name in enumerate(hand.link_names)}
    welded = [
        b for b in spec.bodies if b.name not in moving and b.name not in ("world", hand.root_name)
    ]
    if not welded:
        return
    spec.compiler.fusestatic = True
    for b in spec.bodies:
        if b.name in moving:
            j = moving[b.name]
            I = np.asarray(hand.inertia[j], float)
            b.explicitinertial = True
            b.mass = float(hand.mass[j])
            b.ipos = np.asarray(hand.com[j], float)
            b.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    for b in welded:
        b.explicitinertial = True
        b.mass = 1e-9
        b.ipos = [0.0, 0.0, 0.0]
        b.fullinertia = [1e-12, 1e-12, 1e-12, 0.0, 0.0, 0.0]


def _configure_plates(spec, leaf_names: list[str], round_tips, mu: float, contact: dict) -> None:
    """Every URDF collision geom touches the object only (friction ``mu``, ``contact``'s solref
    and solimp); the fingertip of leaf link k (its one geom, a plate's box; or its sphere, for a
    round tip, whose link's other geoms stay as links that may touch the object) is named
    ``plate{k}``."""
    mujoco = require_mujoco()
    plates: dict[str, list[Any]] = {}  # leaf link name -> its mujoco geom specs
    for g in spec.geoms:
        g.contype, g.conaffinity = 2, 0  # plates touch the object only, never each other
        g.condim = 3
        g.priority = 1  # a plate's condim decides its contacts (MuJoCo mixes by max otherwise)
        g.friction = [mu, 0.0, 0.0]
        g.solref, g.solimp = contact["solref"], contact["solimp"]
        body = g.parent
        while (
            body.name not in leaf_names
            and body.parent is not None
            and body.parent.name != body.name
        ):
            if body.name == "world":
                break
            body = body.parent  # a link welded to a leaf (fixed joint): the leaf's geom
        plates.setdefault(body.name, []).append(g)
    for k, name in enumerate(leaf_names):
        geoms = plates.get(name, [])
        if round_tips[k]:
            geoms = [g for g in geoms if g.type == mujoco.mjtGeom.mjGEOM_SPHERE]
        if len(geoms) != 1:
            what = "sphere" if round_tips[k] else "box"
            raise JaxmanipError(
                f"replay: leaf link {name!r} must carry exactly one collision {what}"
            )
        geoms[0].name = f"plate{k}"


MESH_RINGS = 48  # latitude rings of the superellipsoid's mesh (twice as many sectors)


def _add_object(mujoco, spec, shape: tuple, mass: float, mu: float, contact: dict) -> None:
    """The object: a free body with the inertia of :func:`_inertia64` and one geom, colliding
    with the plates only: ``shape = (radii (3,), exponent)``, a solid ellipsoid at exponent 2, else
    the superellipsoid's mesh (:func:`jaxmanip.kernels.superellipsoid.mesh`; MuJoCo collides
    with its convex hull: docs/replay.md)."""
    radii, e = shape
    body = spec.worldbody.add_body(name="object")
    body.add_freejoint(name="object_free")
    body.explicitinertial = True
    body.mass = mass
    body.inertia = np.diag(_inertia64(radii, mass, e))
    body.ipos = [0.0, 0.0, 0.0]
    if e == 2.0:
        og = body.add_geom(name="object_geom", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=radii)
    else:
        from ..kernels.superellipsoid import mesh

        verts, faces = mesh(radii, e, rings=MESH_RINGS, sectors=2 * MESH_RINGS)
        spec.add_mesh(name="object_mesh", uservert=verts.ravel(), userface=faces.ravel())
        og = body.add_geom(name="object_geom", type=mujoco.mjtGeom.mjGEOM_MESH)
        og.meshname = "object_mesh"
    og.contype, og.conaffinity = 0, 2
    og.condim = 3
    og.friction = [mu, 0.0, 0.0]
    og.solref, og.solimp = contact["solref"], contact["solimp"]
    og.density = 0.0


def _add_actuators(mujoco, spec, joint_names: Sequence[str]) -> None:
    """Two actuators per joint: the motors ``ff_<joint>`` (actuators 0..J-1, carrying
    ``tau_plan + kd qd*``), then the position servos ``pd_<joint>`` (J..2J-1, gains set after
    compiling by :func:`_set_gains`)."""
    for name in joint_names:
        spec.add_actuator(name=f"ff_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    for name in joint_names:
        act = spec.add_actuator(name=f"pd_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE


def _set_gains(
    mujoco, m, hand_qpos: np.ndarray, hand_dof: np.ndarray, q0: np.ndarray, kp_value: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(kp, kd)`` (J,) each, written into the servos of the compiled model ``m``: kp per joint,
    kd = 2 sqrt(kp M_ii) from the hand's mass matrix at the joint angles ``q0`` (J,) (critical
    damping of each joint's own inertia)."""
    J = len(hand_qpos)
    d = mujoco.MjData(m)
    d.qpos[hand_qpos] = q0
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    kp = np.full(J, kp_value)
    kd = 2.0 * np.sqrt(kp * np.diag(M)[hand_dof])
    for j in range(J):
        i = J + j
        m.actuator_gainprm[i, 0] = kp[j]
        m.actuator_biasprm[i, :3] = [0.0, -kp[j], -kd[j]]
    return kp, kd
