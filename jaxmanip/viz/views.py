"""A plan as the views draw it (host-side numpy): the explored tree, the hand's geometry at every
sample, the shared colours, and the plan's summary lines.

Nothing here draws; :mod:`.recording`, :mod:`.figures` and :mod:`.replay` draw what this
computes. Mode names come from :func:`jaxmanip.kernels.contact.mode_name`, reason names from
:data:`jaxmanip.planning.local_planner.REASON_NAMES`, quaternions from :mod:`jaxmanip.kernels.geometry`, plates
and visual boxes from the hand model (:func:`jaxmanip.kernels.hand.plate_frames`,
:func:`jaxmanip.kernels.hand.visual_boxes`); JAX is imported by the functions that need it.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import PlanFileError
from ..io.plan import Plan

DEFAULT_SIZE = (1200, 900)  # figure size in pixels (width, height)
DEFAULT_DPI = 100

AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # object x, y, z axes
# rolling, sliding, lifted (contact.mode_name's letters; "F": a finger lifted on a regrasp edge)
MODE_COLORS = {"R": "#1f77b4", "S": "#ff7f0e", "F": "#7f7f7f"}
MODE_LABELS = {"R": "rolling", "S": "sliding", "F": "lifted"}
LIFTED_ALPHA = 90  # of 255: a lifted finger's plate, translucent
FINGER_COLORS = ("#8c564b", "#9467bd", "#17becf", "#bcbd22", "#e377c2", "#7f7f7f")
PATH_COLOR = "#d62728"
GOAL_COLOR = "#ffbf00"
LINK_COLOR = "#9a9a9a"
DROP_COLOR = "#d62728"  # a replay's drop
# Node colours by the mode of the edge into the node: distinct for up to 16 modes (a four-finger
# hand admits 15 by eq. 19; the paper's, 4), then repeating.
TREE_MODE_COLORS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#aec7e8",
    "#ffbb78",
    "#98df8a",
    "#c5b0d5",
    "#c49c94",
    "#f7b6d2",
    "#9edae5",
    "#dbdb8d",
)


def reason_color(reason: str, default: str = "#000000") -> str:
    """The colour of a rejection reason, by its name (:data:`~jaxmanip.planning.local_planner.REASON_NAMES`:
    ``"joint limit"``, ...); ``default`` for any other (``"unknown"``)."""
    from ..planning.local_planner import REASON_NAMES, Reason

    colors = {
        Reason.NONFINITE: "#7f7f7f",
        Reason.RANK: "#9467bd",
        Reason.OFF_PLATE: "#ff7f0e",
        Reason.JOINT_LIMIT: "#d62728",
        Reason.CONTACT_LOST: "#8c564b",
        Reason.COLLISION: "#e377c2",
        Reason.FORCE: "#1f77b4",
        Reason.TORQUE: "#2ca02c",
    }
    return {REASON_NAMES[r]: c for r, c in colors.items()}.get(reason, default)


def finger_color(i: int) -> str:
    return FINGER_COLORS[i % len(FINGER_COLORS)]


# ----------------------------------------------------------------------------- rotations, modes


def rot_from_wxyz(q) -> np.ndarray:
    """(..., 4) quaternions w, x, y, z (normalised first) -> (..., 3, 3) rotation matrices
    (:func:`jaxmanip.kernels.geometry.matrix_from_quat_wxyz`, on host arrays)."""
    from ..kernels.geometry import matrix_from_quat_wxyz

    return np.asarray(matrix_from_quat_wxyz(np.asarray(q, dtype=np.float64)), dtype=np.float64)


def object_grid(radii, exponent: float = 2.0, sectors: int = 25, rings: int = 13) -> np.ndarray:
    """(sectors, rings, 3) points of the object's surface in its frame for a wireframe: the
    ellipsoid's azimuth-polar grid, at exponent ``e`` each component's signed power ``2 / e``
    (the superellipsoid's parametrisation, :func:`jaxmanip.kernels.superellipsoid.mesh`)."""
    u = np.linspace(0, 2 * np.pi, sectors)[:, None]
    v = np.linspace(0, np.pi, rings)[None, :]
    w = np.stack(np.broadcast_arrays(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)), -1)
    return np.asarray(radii, np.float64) * np.sign(w) * np.abs(w) ** (2.0 / float(exponent))


def quat_xyzw(R) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions x, y, z, w (rerun's order; w >= 0,
    :func:`jaxmanip.kernels.geometry.quat_wxyz_from_matrix`, on host arrays)."""
    from ..kernels.geometry import quat_wxyz_from_matrix

    q = np.asarray(quat_wxyz_from_matrix(np.asarray(R, dtype=np.float64)), dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def mode_names(modes) -> list[str]:
    """(E, F) modes -> one name per row (:func:`jaxmanip.kernels.contact.mode_name`, e.g. ``"RSR"``)."""
    from ..kernels.contact import mode_name

    return [mode_name(m) for m in np.asarray(modes)]


# ----------------------------------------------------------------------------- the tree (Fig. 8)


@dataclasses.dataclass
class Rejected:
    """A candidate no mode could reach: where, from which node, and the reason shown."""

    pos: np.ndarray
    near: int
    reason: str
    mode: str  # the mode whose reason is shown (the most advanced one)
    step: int  # the step at which that mode failed (-1 when unknown)


@dataclasses.dataclass
class TreeView:
    """The explored tree, host-side: n nodes (node 0 the initial pose), the path and the goal."""

    pos: np.ndarray  # (n, 3)
    rot: np.ndarray  # (n, 3, 3)
    parent: np.ndarray  # (n,) -1 for the root
    node_mode: list  # (n,) mode name of the edge into each node; None for the root
    path: list  # node indices root -> last subgoal
    goal_pos: np.ndarray
    goal_rot: np.ndarray
    goal_mode: str
    rejected: list  # Rejected
    candidates: int
    from_meta: bool  # False: no meta.tree, the path alone

    @property
    def n(self) -> int:
        return len(self.parent)

    @property
    def edges(self) -> list[tuple[int, int]]:
        return [(int(p), k) for k, p in enumerate(self.parent) if p >= 0]

    @property
    def labels(self) -> list[str]:
        return [f"{k} {m}" if m else f"{k} init" for k, m in enumerate(self.node_mode)]

    @property
    def goal_label(self) -> str:
        return f"goal {self.goal_mode}"

    def reasons(self) -> dict[str, list[Rejected]]:
        out: dict[str, list[Rejected]] = {}
        for r in self.rejected:
            out.setdefault(r.reason, []).append(r)
        return dict(sorted(out.items(), key=lambda kv: (-len(kv[1]), kv[0])))


def shown_reason(cand: dict, modes: list[str]) -> tuple[str, str, int]:
    """(reason, mode, step) shown for a rejected candidate: that of its most advanced mode."""
    reasons = list(cand.get("reasons") or [])
    if not reasons:
        return "unknown", "", -1
    ff = list(cand.get("first_fail") or [])
    failed = [i for i, r in enumerate(reasons) if r != "ok"] or list(range(len(reasons)))
    if len(ff) == len(reasons):
        i = max(failed, key=lambda i: (ff[i], -i))
        step = int(ff[i])
    else:
        i, step = failed[0], -1
    return str(reasons[i]), (modes[i] if i < len(modes) else ""), step


def tree_view(plan: Plan) -> TreeView:
    """The tree of ``plan.meta.tree`` (or the path alone, for plans without it); PlanFileError
    when the tree is malformed."""
    meta = plan.meta
    goal_pos = np.asarray(plan.nodes.pos[-1], dtype=np.float64)
    goal_rot = np.asarray(plan.nodes.rot[-1], dtype=np.float64)
    seq = mode_names(plan.edges.mode)
    tree = meta.tree
    if isinstance(tree, dict) and tree.get("nodes_pos"):
        try:
            pos = np.asarray(tree["nodes_pos"], dtype=np.float64).reshape(-1, 3)
            rot = rot_from_wxyz(np.asarray(tree["nodes_quat"], dtype=np.float64).reshape(-1, 4))
            parent = np.asarray(tree["parent"], dtype=np.int64).reshape(-1)
            node_mode = list(tree.get("node_mode") or [None] * len(parent))
            path = [int(k) for k in tree.get("path_nodes", [])]
            modes = list(tree.get("modes") or [])
            rejected = []
            cands = list(tree.get("candidates") or [])
            for c in cands:
                if c.get("reachable"):
                    continue
                reason, mode, step = shown_reason(c, modes)
                rejected.append(
                    Rejected(np.asarray(c["pos"], np.float64), int(c["near"]), reason, mode, step)
                )
        except (KeyError, TypeError, ValueError) as e:
            raise PlanFileError(f"meta.tree is malformed: {type(e).__name__}: {e}") from None
        n = len(parent)
        if not (len(pos) == len(rot) == len(node_mode) == n) or any(
            not -1 <= p < n for p in parent
        ):
            raise PlanFileError("meta.tree: nodes_pos, nodes_quat, parent, node_mode disagree")
        if any(not 0 <= k < n for k in path):
            raise PlanFileError("meta.tree: path_nodes out of range")
        return TreeView(
            pos,
            rot,
            parent,
            node_mode,
            path,
            goal_pos,
            goal_rot,
            seq[-1],
            rejected,
            len(cands),
            True,
        )
    E = len(seq)
    return TreeView(
        np.asarray(plan.nodes.pos[:-1], dtype=np.float64),
        np.asarray(plan.nodes.rot[:-1], dtype=np.float64),
        np.arange(-1, E - 1),
        [None] + seq[:-1],
        list(range(E)),
        goal_pos,
        goal_rot,
        seq[-1],
        [],
        int(meta.candidates or 0),
        False,
    )


# ----------------------------------------------------------------------------- the hand (Fig. 10)


@dataclasses.dataclass
class HandTrack:
    """The hand's geometry at every sample (K), from forward kinematics of ``q``.

    boxes: ``box_center (K, B, 3)``, ``box_rot (K, B, 3, 3)``, ``box_quat (K, B, 4)`` (x, y, z,
    w), ``box_half (B, 3)`` (the URDF visual boxes of the links that are not plates); plates:
    ``plate_center (K, F, 3)``, ``plate_rot``, ``plate_quat``, ``plate_half (F, 3)``;
    ``skeleton (K, F, n + 1, 3)``: each finger's joint origins, root to leaf, then the far end of
    its plate; ``joint_pos (K, J, 3)``; ``plate_round (F,)`` bool: the finger ends in a sphere
    (centred at ``plate_center``, radius ``plate_half[f, 0]``), drawn as one.
    """

    box_center: np.ndarray
    box_rot: np.ndarray
    box_quat: np.ndarray
    box_half: np.ndarray
    plate_center: np.ndarray
    plate_rot: np.ndarray
    plate_quat: np.ndarray
    plate_half: np.ndarray
    skeleton: np.ndarray
    joint_pos: np.ndarray
    plate_round: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, bool))


_FK: list[Any] = []  # the jitted batched kinematics, built on first use


def _batched_frames():
    """Link frames and plate frames over samples, ``q (K, J) -> R, p, plate R, plate face``
    (:func:`~jaxmanip.kernels.hand.forward_kinematics`, :func:`~jaxmanip.kernels.hand.plate_frames`), jitted once
    per process (the model is an argument)."""
    if not _FK:
        import jax

        from ..kernels.hand import forward_kinematics, plate_frames

        def frames(model, q):
            R, p = forward_kinematics(model, q)
            return (R, p, *plate_frames(model, R, p))

        _FK.append(jax.jit(jax.vmap(frames, in_axes=(None, 0))))
    return _FK[0]


def hand_track(model, q, urdf_xml: str | None = None) -> HandTrack:
    """Forward kinematics of every sample of ``q (K, J)`` and the boxes to draw (the visual boxes
    of ``urdf_xml``, by default the model's file; none when there is no text)."""
    import jax.numpy as jnp

    from ..kernels.hand import visual_boxes

    q = np.asarray(q)
    R, p, plate_rot, face = (
        np.asarray(a, dtype=np.float64) for a in _batched_frames()(model, jnp.asarray(q))
    )
    K = q.shape[0]
    if urdf_xml is None:
        try:
            urdf_xml = Path(model.urdf_path).read_text()
        except OSError:
            urdf_xml = ""
    leaf = set(np.asarray(model.leaf).tolist())
    boxes = visual_boxes(urdf_xml, model.link_names, model.urdf_path) if urdf_xml else []
    boxes = [b for b in boxes if b[0] not in leaf]  # a leaf link is drawn as its plate
    if boxes:
        j = np.array([b[0] for b in boxes])
        Rv = np.stack([b[1] for b in boxes])
        pv = np.stack([b[2] for b in boxes])
        box_center = p[:, j] + np.einsum("kbxy,by->kbx", R[:, j], pv)
        box_rot = np.einsum("kbxy,byz->kbxz", R[:, j], Rv)
        box_half = np.stack([b[3] for b in boxes])
        box_quat = quat_xyzw(box_rot)
    else:
        box_center, box_rot, box_quat, box_half = (
            np.zeros((K, 0, 3)),
            np.zeros((K, 0, 3, 3)),
            np.zeros((K, 0, 4)),
            np.zeros((0, 3)),
        )
    plate_half = np.asarray(model.plate_size, dtype=np.float64) / 2
    plate_center = face - plate_rot[..., :, 2] * plate_half[None, :, 2:3]  # the box centre
    tip = plate_center + plate_rot[..., :, 0] * plate_half[None, :, 0:1]
    chains = [list(c) for c in model.finger_joints]
    n = max(len(c) for c in chains)
    skel = np.zeros((K, len(chains), n + 1, 3))
    for f, c in enumerate(chains):
        pts = [p[:, j] for j in c] + [tip[:, f]]
        pts += [pts[-1]] * (n + 1 - len(pts))
        skel[:, f] = np.stack(pts, axis=1)
    return HandTrack(
        box_center,
        box_rot,
        box_quat,
        box_half,
        plate_center,
        plate_rot,
        quat_xyzw(plate_rot),
        plate_half,
        skel,
        p,
        np.asarray(model.round_tips, bool),
    )


def plan_hand_track(plan: Plan, model) -> HandTrack:
    """:func:`hand_track` of the plan's ``q``, with the visual boxes of the URDF text in its meta."""
    return hand_track(model, plan.samples.q, plan.meta.model.urdf_xml)


# ----------------------------------------------------------------------------- plan helpers


def model_and_cfg(plan: Plan, model=None, cfg=None):
    """``(cfg, model)``: those given, else the plan's own (:func:`~jaxmanip.io.planfile.plan_model`)."""
    if model is not None and cfg is not None:
        return cfg, model
    from ..io.planfile import plan_model

    try:
        c, m = plan_model(plan)
    except (KeyError, TypeError) as e:
        raise PlanFileError(
            f"plan meta has no usable config/model: {type(e).__name__}: {e}"
        ) from None
    return (cfg or c), (model or m)


def finger_names(F: int) -> list[str]:
    return [f"f{i + 1}" for i in range(F)]


def sample_modes(plan: Plan) -> np.ndarray:
    """(K, F) the mode of every sample (its edge's)."""
    return np.asarray(plan.edges.mode)[np.asarray(plan.samples.edge)]


def edge_lifted(plan: Plan) -> np.ndarray:
    """(E, F) bool: the finger is lifted on the edge (mode code 2, a regrasp edge: its force is
    0 there and its contact point NaN between the edge's ends; docs/views.md, "Lifted
    fingers")."""
    from ..kernels.contact import LIFTED

    return np.asarray(plan.edges.mode) == LIFTED


def sample_lifted(plan: Plan) -> np.ndarray:
    """(K, F) bool: the finger is lifted on the sample's edge (:func:`edge_lifted`)."""
    return edge_lifted(plan)[np.asarray(plan.samples.edge)]


def shown_contacts(points: np.ndarray, lifted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(dot, arrow)`` (..., F) bool: which contacts of ``points (..., F, 3)`` are drawn as a
    point (those with a finite point: not a lifted finger in the air) and which with a force
    arrow (those, less the lifted fingers ``lifted (..., F)``, whose force is 0)."""
    dot = np.all(np.isfinite(points), axis=-1)
    return dot, dot & ~np.asarray(lifted, bool)


def normal_tangential(force: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(f . n, |f - (f . n) n|)`` per contact, ``(..., F, 3) -> (..., F)`` each; a normal that
    is not finite (a lifted finger in the air, whose force is 0) counts as 0, so both are 0
    there."""
    normal = np.where(np.isfinite(normal), normal, 0.0)
    fn = np.einsum("...fx,...fx->...f", force, normal)
    return fn, np.linalg.norm(force - fn[..., None] * normal, axis=-1)


def arrow_length(plan: Plan) -> float:
    """The longest force arrow's length [m]: 0.75 of the object's largest semi-axis (0.15 m for
    the paper's object), so that a small hand's arrows stay at its scale."""
    return 0.75 * float(np.max(plan.meta.model.object_radii))


def force_scale(forces: np.ndarray, length: float = 0.15) -> float:
    """Metres per newton so that the largest force is drawn about ``length`` long (1-2-5 steps;
    forces that are not finite are left out)."""
    norms = np.linalg.norm(forces, axis=-1)
    fmax = float(np.max(norms[np.isfinite(norms)], initial=0.0))
    if not fmax > 0:
        return 0.01
    raw = length / fmax
    e = math.floor(math.log10(raw))
    for m in (5, 2, 1):
        if m * 10**e <= raw:
            return m * 10**e
    return 10**e


MAX_SNAPSHOTS = 11


def snapshot_nodes(seq: list[str], most: int = MAX_SNAPSHOTS) -> list[int]:
    """Path nodes (0 .. E) to draw: all of them, or for long paths the start, the goal, every
    switch, and evenly spaced others up to ``most``."""
    E = len(seq)
    if E + 1 <= most:
        return list(range(E + 1))
    keep = {0, E} | {s for s in range(1, E) if seq[s - 1] != seq[s]}
    for s in np.linspace(0, E, most).round().astype(int):
        if len(keep) >= most:
            break
        keep.add(int(s))
    return sorted(keep)


def node_samples(plan: Plan) -> list[int]:
    """Sample index of each path node: the first sample of every edge, then the last sample."""
    return [int(k) for k in plan.edges.bounds[:, 0]] + [len(plan.samples) - 1]


def _plural(n, word: str) -> str:
    es = "es" if word.endswith(("s", "sh", "ch", "x")) else "s"
    return f"{n} {word}" if n == 1 else f"{n} {word}{es}"


def summary_lines(plan: Plan, tv: TreeView) -> list[str]:
    """The plan in three lines: counts, the mode sequence, the plan's time and samples."""
    meta = plan.meta
    seq = mode_names(plan.edges.mode)
    t = plan.samples.t
    return [
        f"seed {meta.seed}: {len(seq)} edges, {_plural(meta.switches, 'switch')}, "
        f"{_plural(tv.n - 1, 'subgoal')}, {_plural(tv.candidates, 'candidate')}",
        "mode sequence: " + " -> ".join(seq),
        f"plan time {float(t[-1]):.2f} s, {len(t)} samples",
    ]


def perturbation_spec(pert) -> str:
    """``"friction=0.8,..."`` for a report's perturbation, ``""`` when nominal or absent."""
    from ..sim import Perturbation

    try:
        p = Perturbation(**(pert or {}))
    except TypeError:
        return ""
    return "" if p.is_nominal() else p.spec()
