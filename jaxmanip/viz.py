"""The visual record of a plan (DESIGN section 6): a rerun recording and static figures.

Host-only code for finished plans; nothing here is traced. ``rerun`` and ``matplotlib`` are
imported inside the functions that use them, so importing this module costs neither.

Three views, as in the paper's figures, from a plan file (or its arrays, :func:`read_plan`):

* the explored tree over object positions (Fig. 8): every tree node labelled ``"k MODE"`` (``k``
  the order in which it was added, node 0 the initial pose; ``MODE`` the contact mode of the edge
  into it), tree edges, the solution path to the goal, and the rejected candidates coloured by
  the reason REACHABLE gave. A candidate fails in every mode, each for its own reason; the one
  shown is that of the *most advanced* mode, the mode whose trajectory got furthest (largest
  ``first_fail`` step) before it failed, ties going to the first mode in the planner's order
  (RRR first). Plans without ``meta["tree"]`` show the solution path only.
* the orientation Gauss map (Fig. 9): the three principal axes of every node's rotation (the
  columns of ``R``, object axes in the palm frame) as points on the unit sphere, x red, y green,
  z blue; the path's axes traced over the plan's samples and its nodes highlighted.
* the hand and the object along the plan (Fig. 10): links (the URDF's visual boxes), plates (the
  collision boxes), the ellipsoid, contact points coloured by mode (rolling blue, sliding orange)
  and the finger forces on the object as arrows ending at the contact point; time series of the
  joint torques, normal forces and per-finger modes.

Rerun entity paths (palm frame {U}, metres, z up; two timelines: ``time``, the plan's ``t`` as a
duration in seconds, and ``sample``, the sample index ``k``; a node between two edges has two
samples at one ``time``)::

  info                              TextDocument: seed, counts, mode sequence, colour legend
  world                             ViewCoordinates RIGHT_HAND_Z_UP                      static
  world/tree/nodes                  Points3D, one per tree node, labels "k MODE"         static
  world/tree/edges                  LineStrips3D, one 2-point strip per tree edge        static
  world/tree/path                   LineStrips3D, root -> path nodes -> goal             static
  world/tree/goal                   Points3D, label "goal MODE"                          static
  world/tree/rejected/<reason>      Points3D, rejected candidates (reason e.g. joint_limit)
  world/gauss/sphere                Ellipsoids3D, the unit sphere (wireframe)            static
  world/gauss/nodes/{x,y,z}         Points3D, the axes of every tree node                static
  world/gauss/path/{x,y,z}          LineStrips3D + Points3D, the path's axes             static
  world/gauss/current               Arrows3D, the object's axes now                      animated
  world/hand/links                  Boxes3D, the URDF visual boxes of the non-plate links animated
  world/hand/plates                 Boxes3D, one plate per finger                        animated
  world/hand/skeleton               LineStrips3D, joint origins to plate tip per finger  animated
  world/object                      Ellipsoids3D, the object (half_sizes, quaternion)    animated
  world/object/trail                LineStrips3D, the object centre over the plan        static
  world/contacts/points             Points3D, labels "f1 R" (R rolling / S sliding)      animated
  world/contacts/forces             Arrows3D, force of each finger on the object         animated
  plots/tau/<joint>                 Scalars [N m], URDF joint names
  plots/normal_force/<finger>       Scalars [N], f . n (n into the object); fingers f1, f2, ...
  plots/tangential_force/<finger>   Scalars [N], |f - (f . n) n|
  plots/mode/<finger>               Scalars, 0 rolling, 1 sliding
  plots/sliding                     Scalars, the number of sliding contacts

The recording carries a default blueprint: the hand view, the tree and Gauss views, and the
plots. Figures (:func:`write_figures`): ``tree.png``, ``gauss.png``, ``hand.png`` (snapshots at
the start, each subgoal on the path and the goal) and ``timeseries.png``.

A MuJoCo replay (:mod:`jaxmanip.replay`) over its plan: :func:`record_replay` (a recording of
its own, application ``jaxmanip-replay``, entities ``world/sim/*``, ``world/plan/*`` and
``plots/*``, listed there) and :func:`replay_figure` (one PNG, from the report's ``series``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .errors import JaxmanipError, PlanFileError, writable_folder
from .planfile import as_plan

DEFAULT_SIZE = (1200, 900)  # figure size in pixels (width, height)
DEFAULT_DPI = 100

AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")  # object x, y, z axes
MODE_COLORS = {"R": "#1f77b4", "S": "#ff7f0e"}  # rolling, sliding
FINGER_COLORS = ("#8c564b", "#9467bd", "#17becf", "#bcbd22", "#e377c2", "#7f7f7f")
PATH_COLOR = "#d62728"
GOAL_COLOR = "#ffbf00"
LINK_COLOR = "#9a9a9a"
REASON_COLORS = {
    "nonfinite": "#7f7f7f",
    "rank": "#9467bd",
    "off plate": "#ff7f0e",
    "joint limit": "#d62728",
    "contact lost": "#8c564b",
    "collision": "#e377c2",
    "force": "#1f77b4",
    "torque": "#2ca02c",
}
# Node colours by the mode of the edge into the node: distinct for up to 16 modes (a four-finger
# hand admits 15 by eq. 19; the paper's, 4), then repeating.
_TREE_MODE_COLORS = (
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


# ----------------------------------------------------------------------------- plan data (host)


def rot_from_wxyz(q) -> np.ndarray:
    """(..., 4) quaternions w, x, y, z (normalised first) -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_xyzw(R) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions x, y, z, w (rerun's order)."""
    R = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Shepperd: the largest of 4w^2, 4x^2, 4y^2, 4z^2 picks a well-conditioned formula.
    cand = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    i = np.argmax(cand, axis=-1)
    s = 2 * np.sqrt(np.maximum(np.take_along_axis(cand, i[..., None], -1)[..., 0], 1e-300))
    d = lambda a, b: R[..., a, b]  # noqa: E731
    w = np.select(
        [i == 0, i == 1, i == 2],
        [s / 4, (d(2, 1) - d(1, 2)) / s, (d(0, 2) - d(2, 0)) / s],
        (d(1, 0) - d(0, 1)) / s,
    )
    x = np.select(
        [i == 0, i == 1, i == 2],
        [(d(2, 1) - d(1, 2)) / s, s / 4, (d(0, 1) + d(1, 0)) / s],
        (d(0, 2) + d(2, 0)) / s,
    )
    y = np.select(
        [i == 0, i == 1, i == 2],
        [(d(0, 2) - d(2, 0)) / s, (d(0, 1) + d(1, 0)) / s, s / 4],
        (d(1, 2) + d(2, 1)) / s,
    )
    z = np.select(
        [i == 0, i == 1, i == 2],
        [(d(1, 0) - d(0, 1)) / s, (d(0, 2) + d(2, 0)) / s, (d(1, 2) + d(2, 1)) / s],
        s / 4,
    )
    q = np.stack([x, y, z, w], -1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _mode_str(row) -> str:
    return "".join("S" if int(m) == 1 else "R" for m in np.asarray(row))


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
    from_meta: bool  # False: no meta["tree"], the path alone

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


def tree_view(plan: dict) -> TreeView:
    """The tree of ``meta["tree"]`` (or the path alone, for plans without it)."""
    meta = plan["meta"]
    goal_pos = np.asarray(plan["nodes_pos"][-1], dtype=np.float64)
    goal_rot = np.asarray(plan["nodes_rot"][-1], dtype=np.float64)
    seq = [_mode_str(m) for m in plan["mode"]]
    tree = meta.get("tree")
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
        np.asarray(plan["nodes_pos"][:-1], dtype=np.float64),
        np.asarray(plan["nodes_rot"][:-1], dtype=np.float64),
        np.arange(-1, E - 1),
        [None] + seq[:-1],
        list(range(E)),
        goal_pos,
        goal_rot,
        seq[-1],
        [],
        int(meta.get("candidates", 0) or 0),
        False,
    )


@dataclasses.dataclass
class HandTrack:
    """The hand's geometry at every sample (K), from forward kinematics of ``q``.

    boxes: ``box_center (K, B, 3)``, ``box_rot (K, B, 3, 3)``, ``box_half (B, 3)`` (the URDF visual
    boxes of the links that are not plates); plates: ``plate_center (K, F, 3)``, ``plate_rot``,
    ``plate_half (F, 3)``; ``skeleton (K, F, n + 1, 3)``: each finger's joint origins, root to
    leaf, then the far end of its plate; ``joint_pos (K, J, 3)``.
    """

    box_center: np.ndarray
    box_rot: np.ndarray
    box_half: np.ndarray
    plate_center: np.ndarray
    plate_rot: np.ndarray
    plate_half: np.ndarray
    skeleton: np.ndarray
    joint_pos: np.ndarray


def visual_boxes(urdf_xml: str, link_names) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """(link index, R, p, size) of every visual ``<box>`` of the moving links, in link frames."""
    from .hand import rpy_matrix

    try:
        root = ET.fromstring(urdf_xml)
    except ET.ParseError:
        return []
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
            try:
                size = np.array([float(v) for v in box.get("size", "").split()])
                o = vis.find("origin")
                xyz = [
                    float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()
                ]
                rpy = [
                    float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()
                ]
            except ValueError:
                continue
            if size.shape != (3,) or len(xyz) != 3 or len(rpy) != 3:
                continue
            out.append((j, rpy_matrix(rpy), np.array(xyz), size))
    return out


_FK = []


def _batched_fk():
    """forward_kinematics over samples, jitted once per process (the model is an argument)."""
    if not _FK:
        import jax

        from .hand import forward_kinematics

        _FK.append(jax.jit(jax.vmap(forward_kinematics, in_axes=(None, 0))))
    return _FK[0]


def hand_track(model, q, urdf_xml: str | None = None) -> HandTrack:
    """Forward kinematics of every sample of ``q (K, J)`` and the boxes to draw."""
    import jax.numpy as jnp

    q = np.asarray(q)
    R, p = _batched_fk()(model, jnp.asarray(q))
    R, p = np.asarray(R, dtype=np.float64), np.asarray(p, dtype=np.float64)
    K = q.shape[0]
    if urdf_xml is None:
        try:
            urdf_xml = Path(model.urdf_path).read_text()
        except OSError:
            urdf_xml = ""
    leaf = np.asarray(model.leaf)
    boxes = [b for b in visual_boxes(urdf_xml, model.link_names) if b[0] not in set(leaf.tolist())]
    if boxes:
        j = np.array([b[0] for b in boxes])
        Rv = np.stack([b[1] for b in boxes])
        pv = np.stack([b[2] for b in boxes])
        box_center = p[:, j] + np.einsum("kbxy,by->kbx", R[:, j], pv)
        box_rot = np.einsum("kbxy,byz->kbxz", R[:, j], Rv)
        box_half = np.stack([b[3] for b in boxes]) / 2
    else:
        box_center, box_rot, box_half = (
            np.zeros((K, 0, 3)),
            np.zeros((K, 0, 3, 3)),
            np.zeros((0, 3)),
        )
    Rl, pl = R[:, leaf], p[:, leaf]
    plate_center = pl + np.einsum("kfxy,fy->kfx", Rl, np.asarray(model.plate_p))
    plate_rot = np.einsum("kfxy,fyz->kfxz", Rl, np.asarray(model.plate_R))
    plate_half = np.asarray(model.plate_size, dtype=np.float64) / 2
    tip = plate_center + plate_rot[..., :, 0] * plate_half[None, :, 0:1]
    chains = [list(c) for c in model.finger_joints]
    n = max(len(c) for c in chains)
    skel = np.zeros((K, len(chains), n + 1, 3))
    for f, c in enumerate(chains):
        pts = [p[:, j] for j in c] + [tip[:, f]]
        pts += [pts[-1]] * (n + 1 - len(pts))
        skel[:, f] = np.stack(pts, axis=1)
    return HandTrack(box_center, box_rot, box_half, plate_center, plate_rot, plate_half, skel, p)


def _model_and_cfg(plan: dict, model=None, cfg=None):
    if model is not None and cfg is not None:
        return cfg, model
    from .planfile import plan_model

    try:
        c, m = plan_model(plan)
    except (KeyError, TypeError) as e:
        raise PlanFileError(
            f"plan meta has no usable config/model: {type(e).__name__}: {e}"
        ) from None
    return (cfg or c), (model or m)


def _finger_names(F: int) -> list[str]:
    return [f"f{i + 1}" for i in range(F)]


def _force_scale(forces: np.ndarray, length: float = 0.15) -> float:
    """Metres per newton so that the largest force is drawn about ``length`` long (1-2-5 steps)."""
    fmax = float(np.max(np.linalg.norm(forces, axis=-1), initial=0.0))
    if not fmax > 0:
        return 0.01
    raw = length / fmax
    e = math.floor(math.log10(raw))
    for m in (5, 2, 1):
        if m * 10**e <= raw:
            return m * 10**e
    return 10**e


MAX_SNAPSHOTS = 11


def _snapshot_nodes(seq: list[str], most: int = MAX_SNAPSHOTS) -> list[int]:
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


def _node_samples(plan: dict) -> list[int]:
    """Sample index of each path node: the first sample of every edge, then the last sample."""
    edge = np.asarray(plan["edge"])
    firsts = [
        int(np.nonzero(edge == e)[0][0]) for e in range(plan["mode"].shape[0]) if np.any(edge == e)
    ]
    return firsts + [len(edge) - 1]


def _plural(n, word: str) -> str:
    es = "es" if word.endswith(("s", "sh", "ch", "x")) else "s"
    return f"{n} {word}" if n == 1 else f"{n} {word}{es}"


def _summary_lines(plan: dict, tv: TreeView) -> list[str]:
    meta = plan["meta"]
    seq = [_mode_str(m) for m in plan["mode"]]
    return [
        f"seed {meta.get('seed')}: {len(seq)} edges, {_plural(meta.get('switches'), 'switch')}, "
        f"{_plural(tv.n - 1, 'subgoal')}, {_plural(tv.candidates, 'candidate')}",
        "mode sequence: " + " -> ".join(seq),
        f"plan time {float(plan['t'][-1]):.2f} s, {len(plan['t'])} samples",
    ]


# ----------------------------------------------------------------------------- rerun


def _rgb(hex_color: str) -> list[int]:
    h = hex_color.lstrip("#")
    return [int(h[i : i + 2], 16) for i in (0, 2, 4)]


def _entity(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name) or "_"


def _blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="Hand and object (Fig. 10)",
                    origin="/world",
                    contents=["+ $origin/**", "- /world/tree/**", "- /world/gauss/**"],
                ),
                rrb.TextDocumentView(name="Plan", origin="/info"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(name="Tree over positions (Fig. 8)", origin="/world/tree"),
                rrb.Spatial3DView(name="Gauss map (Fig. 9)", origin="/world/gauss"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Joint torques [N m]", origin="/plots/tau"),
                rrb.TimeSeriesView(name="Normal forces [N]", origin="/plots/normal_force"),
                rrb.TimeSeriesView(name="Tangential forces [N]", origin="/plots/tangential_force"),
                rrb.TimeSeriesView(name="Mode (1 = sliding)", origin="/plots/mode"),
            ),
            column_shares=[3, 2, 2],
        ),
        collapse_panels=False,
    )


def record_plan(
    plan=None,
    rrd_path=None,
    *,
    result=None,
    cfg=None,
    model=None,
    spawn: bool = False,
    application_id: str = "jaxmanip",
) -> dict:
    """Write the rerun recording of a plan to ``rrd_path`` (atomically), or stream it to a newly
    spawned viewer (``spawn=True``).

    ``plan``: a plan file path or the arrays dict (:func:`~jaxmanip.planfile.read_plan`,
    :func:`~jaxmanip.planfile.plan_arrays`); or pass ``result`` (a successful
    :class:`~jaxmanip.tree.PlanResult`) with ``cfg`` and ``model`` to record one just planned.
    Returns counts: ``nodes``, ``tree_edges``, ``rejected``, ``frames`` (samples), ``times``
    (distinct time points), ``path`` (the recording's path or None).
    """
    if result is not None:
        from .planfile import plan_arrays

        if cfg is None or model is None:
            raise ValueError("record_plan(result=...) needs cfg and model")
        plan = plan_arrays(result, cfg, model)
    if plan is None:
        raise ValueError("record_plan needs a plan (path or arrays) or a result")
    if rrd_path is None and not spawn:
        raise ValueError("record_plan needs rrd_path or spawn=True")
    plan = as_plan(plan)
    cfg, model = _model_and_cfg(plan, model, cfg)
    tv = tree_view(plan)
    ht = hand_track(model, plan["q"], plan["meta"].get("model", {}).get("urdf_xml"))

    import rerun as rr

    rec = rr.RecordingStream(application_id, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    tmp = None
    if spawn:
        try:
            rec.spawn(default_blueprint=_blueprint())
        except Exception as e:  # the viewer binary missing, no display, ...
            raise ViewerUnavailable(str(e)) from None
    else:
        out = Path(rrd_path)
        d = out.parent if str(out.parent) else Path(".")
        if not d.is_dir():
            raise JaxmanipError(f"{out}: folder {d} does not exist")
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".rrd", dir=d)
        os.close(fd)
        rec.save(tmp, default_blueprint=_blueprint())
    try:
        counts = _log_plan(rr, rec, plan, cfg, model, tv, ht)
        rec.flush()
    except BaseException:
        rec.disconnect()
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise
    rec.disconnect()
    if tmp is not None:
        _chmod_default(tmp)
        os.replace(tmp, rrd_path)
        counts["path"] = str(rrd_path)
    else:
        counts["path"] = None
    return counts


def _chmod_default(path) -> None:
    """Give a mkstemp file (mode 0600) the mode an ordinary new file would get (0666 & ~umask)."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


class ViewerUnavailable(JaxmanipError):
    """The rerun viewer could not be spawned."""


def _log_plan(rr, rec, plan, cfg, model, tv: TreeView, ht: HandTrack) -> dict:
    t = np.asarray(plan["t"], dtype=np.float64)
    K = len(t)
    F = plan["contact_point"].shape[1]
    fingers = _finger_names(F)
    mode_k = np.asarray(plan["mode"])[np.asarray(plan["edge"])]  # (K, F)
    radii = np.asarray(cfg.object.radii, dtype=np.float64)
    scale = _force_scale(plan["contact_force"])

    # --- text
    reasons = tv.reasons()
    legend = "\n".join(
        f"- <span style='color:{REASON_COLORS.get(r, '#000')}'>&#9679;</span> {r}: {len(v)}"
        for r, v in reasons.items()
    )
    text = "\n\n".join(
        [
            "# jaxmanip plan",
            "\n".join(f"- {s}" for s in _summary_lines(plan, tv)),
            "## Tree (Fig. 8)\nNodes labelled *k MODE* (k: order added, MODE: contact mode of the "
            "edge into the node); the path in red, the goal in yellow. Rejected candidates "
            "(reason of the most advanced mode, the one that got furthest):\n"
            + (legend or "- none"),
            "## Gauss map (Fig. 9)\nObject x, y, z axes in the palm frame: red, green, blue; "
            "the path's axes traced along the plan.",
            f"## Hand (Fig. 10)\nContacts blue rolling, orange sliding; force arrows end at the "
            f"contact point, {scale * 100:g} cm per N.",
        ]
    )
    rec.log("info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # --- tree (Fig. 8)
    on_path = set(tv.path)
    rec.log(
        "world/tree/nodes",
        rr.Points3D(
            tv.pos,
            radii=[0.0012 if k in on_path else 0.0008 for k in range(tv.n)],
            colors=[_rgb(PATH_COLOR) if k in on_path else [60, 60, 60] for k in range(tv.n)],
            labels=tv.labels,
            show_labels=True,
        ),
        static=True,
    )
    edges = tv.edges
    rec.log(
        "world/tree/edges",
        rr.LineStrips3D(
            [[tv.pos[a], tv.pos[b]] for a, b in edges] if edges else np.zeros((0, 2, 3)),
            radii=0.0002,
            colors=[120, 120, 120],
        ),
        static=True,
    )
    path_pts = np.concatenate([tv.pos[tv.path], tv.goal_pos[None]])
    rec.log(
        "world/tree/path",
        rr.LineStrips3D([path_pts], radii=0.0005, colors=_rgb(PATH_COLOR), labels=["path"]),
        static=True,
    )
    rec.log(
        "world/tree/goal",
        rr.Points3D(
            tv.goal_pos[None],
            radii=0.0016,
            colors=_rgb(GOAL_COLOR),
            labels=[tv.goal_label],
            show_labels=True,
        ),
        static=True,
    )
    for reason, rs in reasons.items():
        rec.log(
            f"world/tree/rejected/{_entity(reason)}",
            rr.Points3D(
                np.stack([r.pos for r in rs]),
                radii=0.0007,
                colors=_rgb(REASON_COLORS.get(reason, "#000000")),
                labels=[f"{reason} ({r.mode}, step {r.step}, from node {r.near})" for r in rs],
                show_labels=False,
            ),
            static=True,
        )

    # --- Gauss map (Fig. 9)
    rec.log(
        "world/gauss/sphere",
        rr.Ellipsoids3D(
            half_sizes=[[1.0, 1.0, 1.0]],
            colors=[[170, 170, 170]],
            line_radii=0.002,
            fill_mode=rr.components.FillMode.MajorWireframe,
        ),
        static=True,
    )
    path_rot = np.concatenate([tv.rot[tv.path], tv.goal_rot[None]])
    R_k = np.asarray(plan["object_rot"], dtype=np.float64)
    for i, ax in enumerate("xyz"):
        rec.log(
            f"world/gauss/nodes/{ax}",
            rr.Points3D(
                tv.rot[:, :, i],
                radii=0.012,
                colors=_rgb(AXIS_COLORS[i]),
                labels=[f"{k} {ax}" for k in range(tv.n)],
                show_labels=False,
            ),
            static=True,
        )
        rec.log(
            f"world/gauss/path/{ax}",
            rr.LineStrips3D([R_k[:, :, i]], radii=0.006, colors=_rgb(AXIS_COLORS[i])),
            rr.Points3D(
                path_rot[:, :, i],
                radii=0.025,
                colors=_rgb(AXIS_COLORS[i]),
                labels=[str(k) for k in tv.path] + ["goal"],
                show_labels=True,
            ),
            static=True,
        )
    rec.log(
        "world/object/trail",
        rr.LineStrips3D([plan["object_pos"]], radii=0.001, colors=_rgb(PATH_COLOR)),
        static=True,
    )
    rec.log(
        "world/hand/palm",
        rr.Points3D([[0.0, 0.0, 0.0]], radii=0.008, colors=[[60, 60, 60]], labels=["palm {U}"]),
        static=True,
    )

    # --- animation (Fig. 10)
    q_obj = quat_xyzw(R_k)
    q_box = quat_xyzw(ht.box_rot) if ht.box_half.size else None
    q_plate = quat_xyzw(ht.plate_rot)
    c, n, f = plan["contact_point"], plan["contact_normal"], plan["contact_force"]
    plate_colors = [_rgb(FINGER_COLORS[i % len(FINGER_COLORS)]) for i in range(F)]
    for k in range(K):
        rec.set_time("sample", sequence=k)
        rec.set_time("time", duration=float(t[k]))
        rec.log(
            "world/object",
            rr.Ellipsoids3D(
                half_sizes=[radii],
                centers=[plan["object_pos"][k]],
                quaternions=[rr.Quaternion(xyzw=q_obj[k])],
                colors=[[200, 170, 120]],
                line_radii=0.0008,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
        )
        rec.log(
            "world/gauss/current",
            rr.Arrows3D(
                vectors=R_k[k].T,
                origins=np.zeros((3, 3)),
                radii=0.008,
                colors=[_rgb(col) for col in AXIS_COLORS],
            ),
        )
        if q_box is not None:
            rec.log(
                "world/hand/links",
                rr.Boxes3D(
                    half_sizes=ht.box_half,
                    centers=ht.box_center[k],
                    quaternions=[rr.Quaternion(xyzw=v) for v in q_box[k]],
                    colors=[_rgb(LINK_COLOR)],
                    fill_mode=rr.components.FillMode.Solid,
                ),
            )
        rec.log(
            "world/hand/plates",
            rr.Boxes3D(
                half_sizes=ht.plate_half,
                centers=ht.plate_center[k],
                quaternions=[rr.Quaternion(xyzw=v) for v in q_plate[k]],
                colors=plate_colors,
                fill_mode=rr.components.FillMode.Solid,
                labels=fingers,
            ),
        )
        rec.log(
            "world/hand/skeleton",
            rr.LineStrips3D(list(ht.skeleton[k]), radii=0.002, colors=[[50, 50, 50]]),
        )
        mk = mode_k[k]
        rec.log(
            "world/contacts/points",
            rr.Points3D(
                c[k],
                radii=0.006,
                colors=[_rgb(MODE_COLORS["S" if m else "R"]) for m in mk],
                labels=[f"{fingers[i]} {'S' if mk[i] else 'R'}" for i in range(F)],
                show_labels=True,
            ),
        )
        rec.log(
            "world/contacts/forces",
            rr.Arrows3D(
                origins=c[k] - scale * f[k],
                vectors=scale * f[k],
                radii=0.002,
                colors=[_rgb(MODE_COLORS["S" if m else "R"]) for m in mk],
                labels=[f"{np.linalg.norm(f[k, i]):.2f} N" for i in range(F)],
                show_labels=False,
            ),
        )

    # --- time series
    fn = np.einsum("kfx,kfx->kf", f, n)
    ft = np.linalg.norm(f - fn[..., None] * n, axis=-1)
    times = [rr.TimeColumn("sample", sequence=np.arange(K)), rr.TimeColumn("time", duration=t)]
    tau = np.asarray(plan["tau"], dtype=np.float64)
    names = list(model.joint_names)
    finger_of = {j: i for i, ch in enumerate(model.finger_joints) for j in ch}
    for j, name in enumerate(names):
        col = FINGER_COLORS[finger_of.get(j, 0) % len(FINGER_COLORS)]
        path = f"plots/tau/{_entity(name)}"
        rec.log(path, rr.SeriesLines(names=name, colors=_rgb(col)), static=True)
        rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=tau[:, j]))
    for i, fname in enumerate(fingers):
        col = _rgb(FINGER_COLORS[i % len(FINGER_COLORS)])
        for root, vals in (
            ("normal_force", fn[:, i]),
            ("tangential_force", ft[:, i]),
            ("mode", mode_k[:, i].astype(np.float64)),
        ):
            path = f"plots/{root}/{fname}"
            rec.log(path, rr.SeriesLines(names=fname, colors=col), static=True)
            rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=vals))
    rec.log("plots/sliding", rr.SeriesLines(names="sliding contacts"), static=True)
    rec.send_columns(
        "plots/sliding",
        indexes=times,
        columns=rr.Scalars.columns(scalars=mode_k.sum(axis=1).astype(np.float64)),
    )
    return dict(
        nodes=tv.n,
        tree_edges=len(edges),
        rejected=len(tv.rejected),
        frames=K,
        times=len(np.unique(t)),
        force_scale=scale,
    )


# ----------------------------------------------------------------------------- rerun: replays

PLAN_GHOST = "#3a7bd5"  # the plan, drawn under the simulated hand and object
PLAN_ALPHA = 110  # of 255
DROP_COLOR = "#d62728"


def _rgba(hex_color: str, alpha: int = 255) -> list[int]:
    return _rgb(hex_color) + [int(alpha)]


def _lighter(hex_color: str, amount: float = 0.5) -> list[int]:
    return [round(c + (255 - c) * amount) for c in _rgb(hex_color)]


def _replay_blueprint():
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="Replay: simulated (solid) over the plan (translucent blue)",
                    origin="/world",
                ),
                rrb.TextDocumentView(name="Replay", origin="/info"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    name="Object position error [mm]", origin="/plots/position_error"
                ),
                rrb.TimeSeriesView(
                    name="Object orientation error [deg]", origin="/plots/orientation_error"
                ),
                rrb.TimeSeriesView(
                    name="Normal forces, sim and plan [N]", origin="/plots/normal_force"
                ),
                rrb.TimeSeriesView(name="Slip speed [mm/s]", origin="/plots/slip"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def replay_frames(plan: dict, trace) -> tuple[np.ndarray, np.ndarray]:
    """``(states, alive)``: the trace's state indices drawn by :func:`record_replay` (the state
    of every plan sample the replay reached, once each, and its last state), and per plan sample
    (K,) whether the replay reached it (a dropped or truncated trace stops early)."""
    n = int(np.asarray(trace.object_pos).shape[0])
    sample = np.asarray(trace.sample, dtype=np.int64)
    alive = (np.asarray(plan["t"], dtype=np.float64) <= float(trace.time[-1]) + 1e-9) & (sample < n)
    return np.unique(np.append(sample[alive], n - 1)), alive


def record_replay(
    plan: dict, trace, report: dict, path, *, application_id: str = "jaxmanip-replay"
) -> None:
    """Write the rerun recording of a replay (:func:`jaxmanip.replay.replay`'s ``trace`` and
    ``report``) over its plan to ``path`` (atomically).

    The simulated hand and object are drawn solid, the plan's translucent blue (wireframes), at
    the state of every plan sample the replay reached and at its last state (a dropped replay
    stops there; the plan goes on); contact forces of both as arrows ending at their contact
    points (the simulated ones of the plates that touch, the plan's scale for both). One
    timeline, ``time`` [s]. Entity paths (palm frame {U}, metres)::

      info                              TextDocument: summary, per-edge table, legend   static
      world/hand/palm                   Points3D, the palm origin                       static
      world/sim/object                  Ellipsoids3D, the simulated object (its radii)
      world/sim/trail                   LineStrips3D, its centre over the drawn states  static
      world/sim/hand/{links,plates,skeleton}  as record_plan's world/hand/*, from trace.q
      world/sim/contacts/points         Points3D, touching plates' contact points
      world/sim/contacts/forces         Arrows3D, plate-on-object forces
      world/sim/dropped                 Points3D at the last state (a dropped replay only)
      world/plan/object, world/plan/trail, world/plan/hand/*, world/plan/contacts/*  the plan
      plots/position_error              Scalars [mm], at the plan samples reached
      plots/orientation_error           Scalars [deg], at the plan samples reached
      plots/normal_force/<finger>/sim   Scalars [N], every simulated step
      plots/normal_force/<finger>/plan  Scalars [N], at every plan sample
      plots/slip/<finger>               Scalars [mm/s], every simulated step
    """
    import rerun as rr

    plan = as_plan(plan)
    cfg, model = _model_and_cfg(plan)
    urdf_xml = plan["meta"].get("model", {}).get("urdf_xml")
    states, alive = replay_frames(plan, trace)
    ht_plan = hand_track(model, plan["q"], urdf_xml)
    ht_sim = hand_track(model, np.asarray(trace.q)[states], urdf_xml)

    rec = rr.RecordingStream(application_id, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    out = Path(path)
    d = out.parent if str(out.parent) else Path(".")
    if not d.is_dir():
        raise JaxmanipError(f"{out}: folder {d} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".rrd", dir=d)
    os.close(fd)
    rec.save(tmp, default_blueprint=_replay_blueprint())
    try:
        _log_replay(rr, rec, plan, trace, report, cfg, ht_plan, ht_sim, states, alive)
        rec.flush()
    except BaseException:
        rec.disconnect()
        Path(tmp).unlink(missing_ok=True)
        raise
    rec.disconnect()
    _chmod_default(tmp)
    os.replace(tmp, out)


def _log_hand(rr, rec, root: str, ht: HandTrack, k: int, fingers, ghost: bool) -> None:
    fill = rr.components.FillMode.MajorWireframe if ghost else rr.components.FillMode.Solid
    F = len(fingers)
    if ht.box_half.size:
        rec.log(
            f"{root}/links",
            rr.Boxes3D(
                half_sizes=ht.box_half,
                centers=ht.box_center[k],
                quaternions=[rr.Quaternion(xyzw=v) for v in quat_xyzw(ht.box_rot[k])],
                colors=[_rgba(PLAN_GHOST, PLAN_ALPHA) if ghost else _rgb(LINK_COLOR)],
                fill_mode=fill,
            ),
        )
    rec.log(
        f"{root}/plates",
        rr.Boxes3D(
            half_sizes=ht.plate_half,
            centers=ht.plate_center[k],
            quaternions=[rr.Quaternion(xyzw=v) for v in quat_xyzw(ht.plate_rot[k])],
            colors=[_rgba(PLAN_GHOST, PLAN_ALPHA)]
            if ghost
            else [_rgb(FINGER_COLORS[i % len(FINGER_COLORS)]) for i in range(F)],
            fill_mode=fill,
            labels=None if ghost else fingers,
        ),
    )
    rec.log(
        f"{root}/skeleton",
        rr.LineStrips3D(
            list(ht.skeleton[k]),
            radii=0.001 if ghost else 0.002,
            colors=[_rgba(PLAN_GHOST, PLAN_ALPHA) if ghost else [50, 50, 50]],
        ),
    )


def _log_replay(rr, rec, plan, trace, report, cfg, ht_plan, ht_sim, states, alive) -> None:
    from .replay import series as replay_series

    t = np.asarray(plan["t"], dtype=np.float64)
    K = len(t)
    c, f = plan["contact_point"], plan["contact_force"]
    F = c.shape[1]
    fingers = _finger_names(F)
    mode = np.asarray(plan["mode"])
    mode_k = mode[np.asarray(plan["edge"])]  # (K, F)
    pert = report.get("perturbation") or {}
    radii_plan = np.asarray(cfg.object.radii, dtype=np.float64)
    radii_sim = radii_plan * float(pert.get("radii", 1.0))
    scale = _force_scale(f)
    time_s = np.asarray(trace.time, dtype=np.float64)
    pos_s = np.asarray(trace.object_pos, dtype=np.float64)
    rot_s = np.asarray(trace.object_rot, dtype=np.float64)
    force_s = np.asarray(trace.force, dtype=np.float64)
    cpt_s = np.asarray(trace.contact_point, dtype=np.float64)
    edge_s = np.asarray(trace.edge)
    n_steps = force_s.shape[0]
    dropped_at = trace.dropped_at

    # --- text
    from .replay import format_edges, format_report

    try:
        summary = format_report(report)
        table = format_edges(report)
    except (KeyError, TypeError, ValueError):  # a partial report: the figures it has not
        summary, table = "replay", ""
    lines = [
        "# jaxmanip replay (MuJoCo)",
        summary,
        f"perturbation: {_perturbation_spec(pert)}" if _perturbation_spec(pert) else "",
        f"**dropped at t = {dropped_at:.3f} s**: the simulated object is drawn up to then"
        if dropped_at is not None
        else "",
        "## Legend\nSimulated hand and object solid (plates in finger colours), the plan's "
        "translucent blue. Contacts blue rolling, orange sliding (the planned mode); force arrows "
        f"end at the contact point, {scale * 100:g} cm per N, simulated ones where a plate "
        f"touches. {len(states)} simulated states drawn, of {len(time_s)}.",
        f"## Per edge\n```\n{table}\n```" if table else "",
    ]
    text = "\n\n".join(s for s in lines if s)
    rec.log("info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/hand/palm",
        rr.Points3D([[0.0, 0.0, 0.0]], radii=0.008, colors=[[60, 60, 60]], labels=["palm {U}"]),
        static=True,
    )
    rec.log(
        "world/plan/trail",
        rr.LineStrips3D([plan["object_pos"]], radii=0.0008, colors=_rgba(PLAN_GHOST, PLAN_ALPHA)),
        static=True,
    )
    rec.log(
        "world/sim/trail",
        rr.LineStrips3D([pos_s[states]], radii=0.001, colors=_rgb(PATH_COLOR)),
        static=True,
    )

    # --- the plan, at every sample
    q_obj = quat_xyzw(np.asarray(plan["object_rot"], dtype=np.float64))
    for k in range(K):
        rec.set_time("time", duration=float(t[k]))
        rec.log(
            "world/plan/object",
            rr.Ellipsoids3D(
                half_sizes=[radii_plan],
                centers=[plan["object_pos"][k]],
                quaternions=[rr.Quaternion(xyzw=q_obj[k])],
                colors=[_rgba(PLAN_GHOST, PLAN_ALPHA)],
                line_radii=0.0006,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
        )
        _log_hand(rr, rec, "world/plan/hand", ht_plan, k, fingers, ghost=True)
        mk = mode_k[k]
        rec.log(
            "world/plan/contacts/points",
            rr.Points3D(
                c[k],
                radii=0.004,
                colors=[_rgba(PLAN_GHOST, PLAN_ALPHA)],
                labels=[f"{fingers[i]} {'S' if mk[i] else 'R'} plan" for i in range(F)],
                show_labels=False,
            ),
        )
        rec.log(
            "world/plan/contacts/forces",
            rr.Arrows3D(
                origins=c[k] - scale * f[k],
                vectors=scale * f[k],
                radii=0.0015,
                colors=[_rgba(PLAN_GHOST, PLAN_ALPHA)],
                labels=[f"{fingers[i]} plan {np.linalg.norm(f[k, i]):.2f} N" for i in range(F)],
                show_labels=False,
            ),
        )

    # --- the simulation, at the states drawn
    q_sim = quat_xyzw(rot_s[states])
    for row, s in enumerate(states):
        rec.set_time("time", duration=float(time_s[s]))
        rec.log(
            "world/sim/object",
            rr.Ellipsoids3D(
                half_sizes=[radii_sim],
                centers=[pos_s[s]],
                quaternions=[rr.Quaternion(xyzw=q_sim[row])],
                colors=[[200, 170, 120]],
                line_radii=0.0008,
                fill_mode=rr.components.FillMode.MajorWireframe,
            ),
        )
        _log_hand(rr, rec, "world/sim/hand", ht_sim, row, fingers, ghost=False)
        if n_steps == 0:
            continue
        j = min(int(s), n_steps - 1)  # the last state has no step: its step's contacts
        on = np.nonzero(np.all(np.isfinite(cpt_s[j]), axis=1))[0]
        mj = mode[int(edge_s[j])]
        cols = [_rgb(MODE_COLORS["S" if mj[i] else "R"]) for i in on]
        rec.log(
            "world/sim/contacts/points",
            rr.Points3D(
                cpt_s[j, on].reshape(-1, 3),
                radii=0.006,
                colors=cols,
                labels=[f"{fingers[i]} {'S' if mj[i] else 'R'}" for i in on],
                show_labels=True,
            ),
        )
        fs = scale * force_s[j, on].reshape(-1, 3)
        rec.log(
            "world/sim/contacts/forces",
            rr.Arrows3D(
                origins=cpt_s[j, on].reshape(-1, 3) - fs,
                vectors=fs,
                radii=0.002,
                colors=cols,
                labels=[f"{fingers[i]} {np.linalg.norm(force_s[j, i]):.2f} N" for i in on],
                show_labels=False,
            ),
        )
    if dropped_at is not None:
        rec.set_time("time", duration=float(time_s[-1]))
        rec.log(
            "world/sim/dropped",
            rr.Points3D(
                pos_s[-1:],
                radii=0.01,
                colors=_rgb(DROP_COLOR),
                labels=[f"dropped at t = {dropped_at:.3f} s"],
                show_labels=True,
            ),
        )

    # --- time series: errors at the plan samples reached, forces and slip at every step
    ser = report.get("series") or replay_series(plan, trace)
    col = lambda key: np.asarray(ser[key], dtype=np.float64)  # noqa: E731 (None -> NaN)

    def send(path, when, vals, name, color):
        rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
        ok = np.isfinite(vals)
        if ok.any():
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn("time", duration=when[ok])],
                columns=rr.Scalars.columns(scalars=vals[ok]),
            )

    pos_err = np.where(alive, col("pos_err") * 1e3, np.nan)
    rot_err = np.where(alive, col("rot_err_deg"), np.nan)
    send("plots/position_error", t, pos_err, "position error", _rgb(PATH_COLOR))
    send("plots/orientation_error", t, rot_err, "orientation error", _rgb(PATH_COLOR))
    fn_plan = np.einsum("kfx,kfx->kf", f, plan["contact_normal"])
    fn_sim = np.asarray(trace.normal_force, dtype=np.float64).reshape(n_steps, F)
    slip = np.asarray(trace.slip, dtype=np.float64).reshape(n_steps, F) * 1e3
    t_steps = time_s[:n_steps]
    for i, fname in enumerate(fingers):
        fc = FINGER_COLORS[i % len(FINGER_COLORS)]
        send(f"plots/normal_force/{fname}/sim", t_steps, fn_sim[:, i], f"{fname} sim", _rgb(fc))
        send(f"plots/normal_force/{fname}/plan", t, fn_plan[:, i], f"{fname} plan", _lighter(fc))
        send(f"plots/slip/{fname}", t_steps, slip[:, i], fname, _rgb(fc))


def _perturbation_spec(pert) -> str:
    """``"friction=0.8,..."`` for a report's perturbation, ``""`` when nominal or absent."""
    from .replay import Perturbation

    try:
        p = Perturbation(**(pert or {}))
    except TypeError:
        return ""
    return "" if p.is_nominal() else p.spec()


# ----------------------------------------------------------------------------- figures


def require_matplotlib():
    """The matplotlib module, or a JaxmanipError saying how to install it."""
    try:
        import matplotlib
    except ImportError:
        raise JaxmanipError(
            "figures need matplotlib: pip install 'jaxmanip[viz]' (or matplotlib)"
        ) from None
    return matplotlib


def figure_size(size) -> tuple[int, int]:
    """``(width, height)`` in pixels as ints; JaxmanipError unless both are positive."""
    w, h = (int(v) for v in size)
    if w < 1 or h < 1:
        raise JaxmanipError(f"figure size must be positive, got {w}x{h}")
    return w, h


def parse_size(text: str) -> tuple[int, int]:
    """'1200x900' -> (1200, 900); :class:`JaxmanipError` on anything else."""
    import re

    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*(?:px)?\s*", text or "")
    if not m:
        raise JaxmanipError(
            f"--size: expected WIDTHxHEIGHT in pixels (e.g. 1200x900), got {text!r}"
        )
    w, h = int(m.group(1)), int(m.group(2))
    if not (200 <= w <= 10000 and 200 <= h <= 10000):
        raise JaxmanipError(f"--size: width and height must be within 200..10000 px, got {w}x{h}")
    return w, h


def _figure(size, dpi):
    from matplotlib.figure import Figure

    w, h = size
    return Figure(figsize=(w / dpi, h / dpi), dpi=dpi)


def _save(fig, path: Path, dpi: int) -> None:
    tmp = path.with_name(f".tmp-{path.name}")
    fig.savefig(tmp, dpi=dpi, format="png")
    os.replace(tmp, path)


def _equal_3d(ax, pts: np.ndarray, pad: float = 0.05) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * (1 + pad)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


def _tree_figure(plan, tv: TreeView, size, dpi, path: Path) -> None:
    from matplotlib.lines import Line2D

    fig = _figure(size, dpi)
    ax = fig.add_axes((-0.02, 0.06, 0.78, 0.83), projection="3d")
    mm = 1000.0
    P = tv.pos * mm
    G = tv.goal_pos * mm
    for a, b in tv.edges:
        ax.plot(*np.stack([P[a], P[b]]).T, color="#8a8a8a", lw=1.0, zorder=1)
    for r in tv.rejected:
        col = REASON_COLORS.get(r.reason, "#000000")
        ax.plot(*np.stack([P[r.near], r.pos * mm]).T, color=col, alpha=0.35, lw=0.7, ls=":")
    path_pts = np.concatenate([P[tv.path], G[None]])
    ax.plot(*path_pts.T, color=PATH_COLOR, lw=3.0, zorder=3)
    modes = sorted({m for m in tv.node_mode if m}) or []
    mcol = {m: _TREE_MODE_COLORS[i % len(_TREE_MODE_COLORS)] for i, m in enumerate(modes)}
    handles = []
    for m in modes:
        idx = [k for k, mm_ in enumerate(tv.node_mode) if mm_ == m]
        ax.scatter(*P[idx].T, s=45, color=mcol[m], edgecolors="k", linewidths=0.5, depthshade=False)
        handles.append(
            Line2D([], [], marker="o", ls="", color=mcol[m], mec="k", label=f"node reached by {m}")
        )
    ax.scatter(*P[[0]].T, s=70, color="k", marker="s", depthshade=False)
    handles.append(Line2D([], [], marker="s", ls="", color="k", label="initial pose (node 0)"))
    ax.scatter(
        *P[tv.path].T,
        s=120,
        facecolors="none",
        edgecolors=PATH_COLOR,
        linewidths=2,
        depthshade=False,
    )
    ax.scatter(
        *G, s=260, color=GOAL_COLOR, marker="*", edgecolors="k", linewidths=0.8, depthshade=False
    )
    handles.append(Line2D([], [], color=PATH_COLOR, lw=3, label="solution path"))
    handles.append(
        Line2D([], [], marker="*", ls="", color=GOAL_COLOR, mec="k", ms=14, label=tv.goal_label)
    )
    for reason, rs in tv.reasons().items():
        X = np.stack([r.pos for r in rs]) * mm
        col = REASON_COLORS.get(reason, "#000000")
        ax.scatter(*X.T, s=40, color=col, marker="x", linewidths=1.6, depthshade=False)
        handles.append(
            Line2D(
                [],
                [],
                marker="x",
                ls="",
                color=col,
                mew=1.8,
                label=f"rejected: {reason} ({len(rs)})",
            )
        )
    if tv.rejected:
        handles.append(Line2D([], [], color="#999999", ls=":", label="rejected, from its node"))
    handles.append(Line2D([], [], color="#8a8a8a", lw=1, label="tree edge"))
    allp = np.concatenate(
        [P, G[None]] + ([np.stack([r.pos for r in tv.rejected]) * mm] if tv.rejected else [])
    )
    span = float(np.max(np.ptp(allp, axis=0))) or 1.0
    off = 0.015 * span
    for k, lab in enumerate(tv.labels):
        bold = k in set(tv.path)
        ax.text(
            *(P[k] + off),
            lab,
            fontsize="small" if bold else "x-small",
            fontweight="bold" if bold else "normal",
            color="k" if bold else "#444444",
            zorder=5,
        )
    ax.text(*(G + off), tv.goal_label, fontsize="small", fontweight="bold", zorder=5)
    _equal_3d(ax, allp, pad=0.08)
    ax.set_box_aspect((1, 1, 1), zoom=1.04)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.view_init(elev=22, azim=-58)
    fig.legend(
        handles=handles,
        loc="center right",
        bbox_to_anchor=(0.995, 0.5),
        fontsize="small",
        frameon=False,
    )
    lines = _summary_lines(plan, tv)
    fig.suptitle(
        "Explored tree over object positions (Fig. 8)\n" + lines[0] + "; " + lines[1],
        fontsize="medium",
    )
    note = "labels: k MODE = order added, mode of the edge into the node"
    if tv.rejected:
        note += "; a rejected candidate shows the reason of its most advanced mode"
    if not tv.from_meta:
        note = "plan has no meta.tree: solution path only"
    fig.text(0.01, 0.01, note, fontsize="x-small", color="#444444")
    _save(fig, path, dpi)


def _sphere_wire(ax, n_lat=7, n_lon=12):
    u = np.linspace(0, 2 * np.pi, 121)
    for lat in np.linspace(-np.pi / 2, np.pi / 2, n_lat)[1:-1]:
        ax.plot(
            np.cos(lat) * np.cos(u),
            np.cos(lat) * np.sin(u),
            np.full_like(u, np.sin(lat)),
            color="#d0d0d0",
            lw=0.6,
            zorder=0,
        )
    v = np.linspace(-np.pi / 2, np.pi / 2, 61)
    for lon in np.linspace(0, np.pi, n_lon // 2, endpoint=False):
        for s in (1, -1):
            ax.plot(
                s * np.cos(v) * np.cos(lon),
                s * np.cos(v) * np.sin(lon),
                np.sin(v),
                color="#d0d0d0",
                lw=0.6,
                zorder=0,
            )


def _gauss_figure(plan, tv: TreeView, size, dpi, path: Path) -> None:
    from matplotlib.lines import Line2D

    fig = _figure(size, dpi)
    R_k = np.asarray(plan["object_rot"], dtype=np.float64)
    path_rot = np.concatenate([tv.rot[tv.path], tv.goal_rot[None]])
    labs = [str(k) for k in tv.path] + ["goal"]
    # the whole sphere on the left
    ax = fig.add_axes((-0.03, 0.02, 0.62, 0.86), projection="3d")
    _sphere_wire(ax)
    for i in range(3):
        col = AXIS_COLORS[i]
        ax.scatter(*tv.rot[:, :, i].T, s=16, color=col, alpha=0.45, depthshade=False)
        ax.plot(*R_k[:, :, i].T, color=col, lw=1.8)
        ax.scatter(
            *path_rot[:-1, :, i].T,
            s=34,
            color=col,
            edgecolors="k",
            linewidths=0.7,
            depthshade=False,
        )
        ax.scatter(
            *path_rot[-1, :, i],
            s=130,
            color=GOAL_COLOR,
            marker="*",
            edgecolors="k",
            linewidths=0.7,
            depthshade=False,
        )
        e = np.eye(3)[i]
        ax.plot(*np.stack([0 * e, 1.3 * e]).T, color="#777777", lw=0.8, ls="--")
        ax.text(*(1.36 * e), "xyz"[i] + "$_U$", color="#333333", fontsize="medium")
    ax.scatter([0], [0], [0], s=8, color="#777777", depthshade=False)
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(-1.0, 1.0)
    ax.set_zlim(-1.0, 1.0)
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.set_axis_off()
    ax.view_init(elev=24, azim=40)
    # close-ups: each axis' points in an azimuthal equidistant map about its initial direction
    R0 = tv.rot[0]
    for i in range(3):
        a = fig.add_axes((0.6, 0.66 - 0.31 * i, 0.2, 0.25))
        e, ea, eb = R0[:, i], R0[:, (i + 1) % 3], R0[:, (i + 2) % 3]

        def proj(V, e=e, ea=ea, eb=eb):
            V = np.asarray(V).reshape(-1, 3)
            c = np.clip(V @ e, -1.0, 1.0)
            th = np.degrees(np.arccos(c))
            d = V - c[:, None] * e
            nd = np.linalg.norm(d, axis=1)
            nd = np.where(nd > 1e-12, nd, 1.0)
            return np.stack([(d @ ea) / nd * th, (d @ eb) / nd * th], axis=1)

        col = AXIS_COLORS[i]
        a.scatter(*proj(tv.rot[:, :, i]).T, s=22, color=col, alpha=0.45, lw=0)
        a.plot(*proj(R_k[:, :, i]).T, color=col, lw=1.8)
        P = proj(path_rot[:, :, i])
        a.scatter(*P[:-1].T, s=40, color=col, edgecolors="k", linewidths=0.7, zorder=4)
        a.scatter(
            *P[-1], s=160, color=GOAL_COLOR, marker="*", edgecolors="k", linewidths=0.7, zorder=5
        )
        for j, lab in enumerate(labs):
            a.annotate(lab, P[j], xytext=(4, 3), textcoords="offset points", fontsize="x-small")
        a.set_aspect("equal", adjustable="datalim")
        a.axhline(0, color="#cccccc", lw=0.6, zorder=0)
        a.axvline(0, color="#cccccc", lw=0.6, zorder=0)
        ax_ = "xyz"
        a.set_xlabel(f"toward {ax_[(i + 1) % 3]}$_0$ [deg]", fontsize="x-small", labelpad=1)
        a.set_ylabel(f"toward {ax_[(i + 2) % 3]}$_0$ [deg]", fontsize="x-small", labelpad=1)
        a.set_title(
            f"object {ax_[i]} axis about its start {ax_[i]}$_0$", fontsize="small", color=col, pad=3
        )
        a.tick_params(labelsize="x-small")
        a.grid(True, lw=0.3, alpha=0.5)
    handles = [
        Line2D(
            [],
            [],
            marker="o",
            ls="",
            color=AXIS_COLORS[i],
            alpha=0.5,
            label=f"{'xyz'[i]} axis, tree nodes",
        )
        for i in range(3)
    ]
    handles += [
        Line2D([], [], color="#555555", lw=1.8, label="path, along the plan"),
        Line2D([], [], marker="o", ls="", color="#bbbbbb", mec="k", label="path nodes (labelled)"),
        Line2D([], [], marker="*", ls="", color=GOAL_COLOR, mec="k", ms=13, label="goal"),
    ]
    fig.legend(
        handles=handles,
        loc="center right",
        bbox_to_anchor=(0.998, 0.5),
        fontsize="x-small",
        frameon=False,
    )
    fig.suptitle(
        "Orientation Gauss map (Fig. 9): principal axes of every subgoal's rotation on the unit "
        "sphere\n" + _summary_lines(plan, tv)[1],
        fontsize="medium",
    )
    fig.text(
        0.01,
        0.01,
        "palm frame {U}; close-ups: angle from the start axis, "
        "in the plane of the other two start axes",
        fontsize="x-small",
        color="#444444",
    )
    _save(fig, path, dpi)


def _box_faces(center, rot, half):
    s = np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64
    )
    V = center + (s * half) @ rot.T
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [V[list(f)] for f in idx]


def _ellipsoid_wire(ax, center, rot, radii, color="#c8a060"):
    u = np.linspace(0, 2 * np.pi, 25)
    v = np.linspace(0, np.pi, 13)
    X = np.stack(
        [
            np.outer(np.cos(u), np.sin(v)) * radii[0],
            np.outer(np.sin(u), np.sin(v)) * radii[1],
            np.outer(np.ones_like(u), np.cos(v)) * radii[2],
        ],
        -1,
    )
    W = X @ rot.T + center
    ax.plot_wireframe(W[..., 0], W[..., 1], W[..., 2], color=color, lw=0.45, alpha=0.7)


def _hand_figure(plan, tv, ht: HandTrack, radii, size, dpi, path: Path) -> None:
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ks = _node_samples(plan)
    seq = [_mode_str(m) for m in plan["mode"]]
    E = len(seq)
    sel = _snapshot_nodes(seq)
    n = len(sel)
    w, h = size
    ncols = max(1, min(n + 1, round(math.sqrt((n + 1) * w / h))))
    nrows = math.ceil((n + 1) / ncols)
    fig = _figure(size, dpi)
    c, f = plan["contact_point"], plan["contact_force"]
    mode_k = np.asarray(plan["mode"])[np.asarray(plan["edge"])]
    scale = _force_scale(f)
    # common limits: the hand and the object over every snapshot
    ks_sel = [ks[s] for s in sel]
    pts = [ht.skeleton[ks_sel].reshape(-1, 3), ht.plate_center[ks_sel].reshape(-1, 3)]
    for k in ks_sel:
        pts.append(plan["object_pos"][k] + np.diag(radii) @ plan["object_rot"][k].T)
        pts.append(plan["object_pos"][k] - np.diag(radii) @ plan["object_rot"][k].T)
        pts.append(c[k] - scale * f[k])
    pts = np.concatenate(pts + [np.zeros((1, 3))])
    names = (
        ["start"]
        + [
            f"subgoal {tv.path[e]}" if tv.from_meta and len(tv.path) == E else f"subgoal {e}"
            for e in range(1, E)
        ]
        + ["goal"]
    )
    gs = fig.add_gridspec(
        nrows, ncols, left=0.0, right=1.0, bottom=0.0, top=0.88, wspace=0.0, hspace=0.12
    )
    F = c.shape[1]
    for slot, s in enumerate(sel):
        k = ks[s]
        ax = fig.add_subplot(gs[slot // ncols, slot % ncols], projection="3d")
        ax.computed_zorder = False  # draw in order: hand, object, then contacts and forces on top
        polys, cols = [], []
        for b in range(ht.box_half.shape[0]):
            polys += _box_faces(ht.box_center[k, b], ht.box_rot[k, b], ht.box_half[b])
            cols += [LINK_COLOR] * 6
        for i in range(F):
            polys += _box_faces(ht.plate_center[k, i], ht.plate_rot[k, i], ht.plate_half[i])
            cols += [FINGER_COLORS[i % len(FINGER_COLORS)]] * 6
        ax.add_collection3d(
            Poly3DCollection(
                polys, facecolors=cols, edgecolors="#333333", linewidths=0.3, alpha=0.9
            )
        )
        for i in range(F):
            ax.plot(*ht.skeleton[k, i].T, color="#333333", lw=0.8)
        _ellipsoid_wire(ax, plan["object_pos"][k], plan["object_rot"][k], radii)
        mk = mode_k[k]
        mc = [MODE_COLORS["S" if m else "R"] for m in mk]
        ax.scatter(
            *c[k].T, s=28, color=mc, edgecolors="k", linewidths=0.5, depthshade=False, zorder=6
        )
        o = c[k] - scale * f[k]
        ax.quiver(*o.T, *(scale * f[k]).T, color=mc, lw=1.6, arrow_length_ratio=0.25)
        ax.scatter([0], [0], [0], s=20, color="k", marker="s", depthshade=False)
        _equal_3d(ax, pts, pad=0.0)
        ax.set_box_aspect((1, 1, 1), zoom=1.45)
        ax.view_init(elev=18, azim=-62)
        ax.set_axis_off()
        into = seq[s - 1] if s > 0 else None
        out = seq[s] if s < E else None
        if into and out:
            modes = f"{into} → {out}" + ("  (switch)" if into != out else "")
        else:
            modes = f"out by {out}" if out else f"in by {into}"
        switch = into and out and into != out
        ax.set_title(
            f"{names[s]}, t = {float(plan['t'][k]):.2f} s\n{modes}",
            fontsize="small",
            color=PATH_COLOR if switch else "k",
            pad=0,
        )
    # legend panel
    ax = fig.add_subplot(gs[n // ncols, n % ncols]) if n < nrows * ncols else None
    handles = [
        Line2D([], [], color=LINK_COLOR, lw=6, label="links (URDF visual boxes)"),
        *[
            Line2D(
                [],
                [],
                color=FINGER_COLORS[i % len(FINGER_COLORS)],
                lw=6,
                label=f"plate of finger {i + 1}",
            )
            for i in range(F)
        ],
        Line2D([], [], color="#c8a060", lw=1, label="object (ellipsoid)"),
        Line2D([], [], marker="o", ls="", color=MODE_COLORS["R"], mec="k", label="rolling contact"),
        Line2D([], [], marker="o", ls="", color=MODE_COLORS["S"], mec="k", label="sliding contact"),
        Line2D(
            [], [], color="k", lw=1.6, label=f"finger force on object, {scale * 100:g} cm per N"
        ),
        Line2D([], [], marker="s", ls="", color="k", label="palm origin"),
    ]
    if ax is not None:
        ax.set_axis_off()
        ax.legend(handles=handles, loc="center", fontsize="small", frameon=False)
    else:
        fig.legend(handles=handles, loc="lower right", fontsize="x-small", frameon=False)
    which = (
        "each subgoal on the path"
        if n == E + 1
        else f"{n - 2} of the {E - 1} subgoals on the path (every switch)"
    )
    fig.suptitle(
        f"Hand and object at the start, {which} and the goal (Fig. 10)\n"
        + _summary_lines(plan, tv)[1],
        fontsize="medium",
    )
    _save(fig, path, dpi)


def _timeseries_figure(plan, tv, model, size, dpi, path: Path) -> None:
    t = np.asarray(plan["t"], dtype=np.float64)
    tau = np.asarray(plan["tau"], dtype=np.float64)
    f, n = plan["contact_force"], plan["contact_normal"]
    fn = np.einsum("kfx,kfx->kf", f, n)
    ft = np.linalg.norm(f - fn[..., None] * n, axis=-1)
    mode = np.asarray(plan["mode"])
    edge = np.asarray(plan["edge"])
    F = f.shape[1]
    fig = _figure(size, dpi)
    axs = fig.subplots(4, 1, sharex=True, gridspec_kw=dict(height_ratios=[3, 2, 2, 1.2]))
    fig.subplots_adjust(left=0.08, right=0.8, top=0.93, bottom=0.07, hspace=0.12)
    finger_of = {j: i for i, ch in enumerate(model.finger_joints) for j in ch}
    pos_in = {j: p for ch in model.finger_joints for p, j in enumerate(ch)}
    styles = ["-", "--", ":", "-."]

    def per_edge(a, y, **kw):
        # draw each edge separately, so the jumps at nodes are not joined by a slanted line
        for e in np.unique(edge):
            idx = edge == e
            a.plot(t[idx], y[idx], **(kw if e == 0 else {**kw, "label": None}))

    for j, name in enumerate(model.joint_names):
        per_edge(
            axs[0],
            tau[:, j],
            color=FINGER_COLORS[finger_of.get(j, 0) % len(FINGER_COLORS)],
            ls=styles[pos_in.get(j, 0) % 4],
            lw=1.3,
            label=name,
        )
    eff = np.asarray(model.effort)
    for n_lim, lim in enumerate(sorted(set(np.round(eff, 9).tolist()))):
        for sgn in (1, -1):
            label = "effort limits" if n_lim == 0 and sgn == 1 else None
            axs[0].axhline(sgn * lim, color="#999999", lw=0.7, ls="--", label=label)
    axs[0].set_ylabel("joint torque [N m]")
    axs[0].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small", frameon=False)
    for i in range(F):
        col = FINGER_COLORS[i % len(FINGER_COLORS)]
        per_edge(axs[1], fn[:, i], color=col, lw=1.5, label=f"finger {i + 1}")
        per_edge(axs[2], ft[:, i], color=col, lw=1.5, label=f"finger {i + 1}")
    axs[1].set_ylabel("normal force [N]")
    axs[1].legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small", frameon=False)
    axs[2].set_ylabel("tangential |f_t| [N]")
    ax = axs[3]
    for e in range(mode.shape[0]):
        idx = np.nonzero(edge == e)[0]
        if not len(idx):
            continue
        t0, t1 = t[idx[0]], t[idx[-1]]
        for i in range(F):
            ax.broken_barh(
                [(t0, t1 - t0)], (i + 0.1, 0.8), color=MODE_COLORS["S" if mode[e, i] else "R"]
            )
        ax.text(
            (t0 + t1) / 2,
            F + 0.15,
            _mode_str(mode[e]),
            ha="center",
            va="bottom",
            fontsize="x-small",
        )
    ax.set_ylim(0, F + 0.9)
    ax.set_yticks(np.arange(F) + 0.5, [f"finger {i + 1}" for i in range(F)], fontsize="x-small")
    ax.set_xlabel("t [s]")
    from matplotlib.patches import Patch

    ax.legend(
        handles=[
            Patch(color=MODE_COLORS["R"], label="rolling"),
            Patch(color=MODE_COLORS["S"], label="sliding"),
        ],
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize="x-small",
        frameon=False,
    )
    for k in _node_samples(plan)[1:-1]:
        for a in axs:
            a.axvline(t[k], color="#bbbbbb", lw=0.8, ls=":")
    for a in axs[:3]:
        a.grid(True, lw=0.3, alpha=0.5)
    axs[-1].set_xlim(t[0], t[-1])
    fig.suptitle(
        "Torques, contact forces and modes along the plan\n" + _summary_lines(plan, tv)[1],
        fontsize="medium",
    )
    _save(fig, path, dpi)


def write_figures(
    plan,
    out_dir,
    size: tuple[int, int] = DEFAULT_SIZE,
    dpi: int = DEFAULT_DPI,
    *,
    cfg=None,
    model=None,
) -> dict[str, Path]:
    """Static PNGs of a plan (matplotlib, Agg): ``tree.png`` (Fig. 8), ``gauss.png`` (Fig. 9),
    ``hand.png`` (Fig. 10-like snapshots) and ``timeseries.png``, each exactly ``size`` pixels
    (width, height; figsize = size / dpi). Returns name -> path."""
    matplotlib = require_matplotlib()
    plan = as_plan(plan)
    w, h = figure_size(size)
    out = writable_folder(out_dir, "figures folder")
    cfg, model = _model_and_cfg(plan, model, cfg)
    tv = tree_view(plan)
    ht = hand_track(model, plan["q"], plan["meta"].get("model", {}).get("urdf_xml"))
    radii = np.asarray(cfg.object.radii, dtype=np.float64)
    scale = min(w / DEFAULT_SIZE[0], h / DEFAULT_SIZE[1])
    rc = {"font.size": max(5.0, 10.0 * scale), "axes.titlesize": "medium", "savefig.dpi": dpi}
    paths = {name: out / f"{name}.png" for name in ("tree", "gauss", "hand", "timeseries")}
    with matplotlib.rc_context(rc):
        _tree_figure(plan, tv, (w, h), dpi, paths["tree"])
        _gauss_figure(plan, tv, (w, h), dpi, paths["gauss"])
        _hand_figure(plan, tv, ht, radii, (w, h), dpi, paths["hand"])
        _timeseries_figure(plan, tv, model, (w, h), dpi, paths["timeseries"])
    return paths


def _num(x, scale: float = 1.0, fmt: str = ".3f") -> str:
    """A report figure (None after a JSON load, NaN) for a title."""
    try:
        v = float(x) * scale
    except (TypeError, ValueError):
        return "n/a"
    return format(v, fmt) if math.isfinite(v) else "n/a"


def replay_figure(
    plan: dict,
    report: dict,
    path,
    size: tuple[int, int] = DEFAULT_SIZE,
    dpi: int = DEFAULT_DPI,
) -> None:
    """A static PNG (matplotlib, Agg) of a replay, exactly ``size`` pixels, from
    ``report["series"]`` alone (so from a saved JSON report too: ``None`` is read as NaN): the
    object's position error [mm] and orientation error [deg] over time, the normal forces
    simulated (solid) and planned (dashed) per finger, and the slip speed per finger with the
    edges in which the plan has it slide shaded. Edge boundaries dotted, a drop in red."""
    matplotlib = require_matplotlib()
    plan = as_plan(plan)
    w, h = figure_size(size)
    path = Path(path)
    d = path.parent if str(path.parent) else Path(".")
    if not d.is_dir():
        raise JaxmanipError(f"{path}: folder {d} does not exist")
    try:
        ser = report["series"]
        t = np.asarray(ser["t"], dtype=np.float64)
        edge = np.asarray(ser["edge"], dtype=np.int64)
        K = t.shape[0]
        pos = np.asarray(ser["pos_err"], dtype=np.float64).reshape(K) * 1e3
        rot = np.asarray(ser["rot_err_deg"], dtype=np.float64).reshape(K)
        fn_sim = np.asarray(ser["fn_sim"], dtype=np.float64).reshape(K, -1)
        fn_plan = np.asarray(ser["fn_plan"], dtype=np.float64).reshape(K, -1)
        slip = np.asarray(ser["slip"], dtype=np.float64).reshape(K, -1) * 1e3
    except (KeyError, TypeError, ValueError) as e:
        raise JaxmanipError(
            f"replay report has no usable series: {type(e).__name__}: {e}"
        ) from None
    mode = np.asarray(plan["mode"])
    E, F = mode.shape
    if K != len(plan["t"]) or fn_sim.shape[1] != F or (K and not 0 <= edge.min() <= edge.max() < E):
        raise JaxmanipError(
            f"replay report does not match the plan: {K} samples of {fn_sim.shape[1]} fingers, "
            f"the plan has {len(plan['t'])} of {F} in {E} edges"
        )
    scale = min(w / DEFAULT_SIZE[0], h / DEFAULT_SIZE[1])
    rc = {"font.size": max(5.0, 10.0 * scale), "axes.titlesize": "medium", "savefig.dpi": dpi}
    with matplotlib.rc_context(rc):
        _replay_figure(plan, report, t, edge, pos, rot, fn_sim, fn_plan, slip, (w, h), dpi, path)


def _replay_figure(plan, report, t, edge, pos, rot, fn_sim, fn_plan, slip, size, dpi, path):
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    mode = np.asarray(plan["mode"])
    E, F = mode.shape
    fig = _figure(size, dpi)
    axs = fig.subplots(4, 1, sharex=True, gridspec_kw=dict(height_ratios=[2, 2, 3, 3]))
    fig.subplots_adjust(left=0.08, right=0.8, top=0.9, bottom=0.07, hspace=0.12)
    spans = {}  # edge -> (t first, t last)
    for e in range(E):
        idx = np.nonzero(edge == e)[0]
        if len(idx):
            spans[e] = (float(t[idx[0]]), float(t[idx[-1]]))

    def per_edge(a, y, **kw):
        # each edge on its own, so the jumps at the nodes are not joined by a slanted line
        first = True
        for e in spans:
            idx = edge == e
            a.plot(t[idx], y[idx], **(kw if first else {**kw, "label": None}))
            first = False

    legend = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small", frameon=False)
    per_edge(axs[0], pos, color=PATH_COLOR, lw=1.5, label="simulated - plan")
    axs[0].set_ylabel("position err. [mm]")
    per_edge(axs[1], rot, color=PATH_COLOR, lw=1.5, label="simulated vs plan")
    axs[1].set_ylabel("orientation err. [deg]")
    for i in range(F):
        col = FINGER_COLORS[i % len(FINGER_COLORS)]
        per_edge(axs[2], fn_sim[:, i], color=col, lw=1.5, label=f"finger {i + 1}")
        per_edge(axs[2], fn_plan[:, i], color=col, lw=1.2, ls="--")
    axs[2].set_ylabel("normal force [N]")
    handles = [
        Line2D([], [], color=FINGER_COLORS[i % len(FINGER_COLORS)], lw=3, label=f"finger {i + 1}")
        for i in range(F)
    ]
    handles += [
        Line2D([], [], color="k", lw=1.5, label="simulated"),
        Line2D([], [], color="k", lw=1.2, ls="--", label="plan"),
    ]
    axs[2].legend(handles=handles, **legend)
    # slip: log scale (rolling slip is orders of magnitude below planned sliding); zeros and
    # NaN are gaps. Planned sliding: a light band over the panel and a strip per finger on top.
    ax = axs[3]
    positive = np.where(slip > 0, slip, np.nan)
    for i in range(F):
        col = FINGER_COLORS[i % len(FINGER_COLORS)]
        per_edge(ax, positive[:, i], color=col, lw=1.3, label=f"finger {i + 1}")
        for e, (t0, t1) in spans.items():
            if mode[e, i]:
                ax.axvspan(t0, t1, color=col, alpha=0.08, lw=0)
                ax.axvspan(t0, t1, ymin=1 - 0.04 * (i + 1), ymax=1 - 0.04 * i, color=col, lw=0)
    if np.isfinite(positive).any():
        ax.set_yscale("log")
        # headroom: the data below the strips
        lo, hi = (math.log10(v) for v in ax.get_ylim())
        ax.set_ylim(top=10 ** (lo + (hi - lo) / (1 - 0.04 * F - 0.03)))
    ax.set_ylabel("slip speed [mm/s]")
    ax.set_xlabel("t [s]")
    handles = [
        Line2D([], [], color=FINGER_COLORS[i % len(FINGER_COLORS)], lw=1.3, label=f"finger {i + 1}")
        for i in range(F)
    ]
    handles.append(Patch(color="#bbbbbb", label="planned sliding\n(strip: which finger)"))
    ax.legend(handles=handles, **legend)
    for e, (t0, t1) in spans.items():
        axs[0].text(
            (t0 + t1) / 2,
            1.02,
            _mode_str(mode[e]),
            ha="center",
            va="bottom",
            fontsize="x-small",
            transform=axs[0].get_xaxis_transform(),
        )
        if e > 0:
            for a in axs:
                a.axvline(t0, color="#bbbbbb", lw=0.8, ls=":")
    dropped_at = report.get("dropped_at")
    if dropped_at is not None:
        for a in axs:
            a.axvline(float(dropped_at), color=DROP_COLOR, lw=1.2)
        axs[0].plot([], [], color=DROP_COLOR, lw=1.2, label=f"dropped, t = {dropped_at:.3f} s")
    axs[0].legend(**legend)
    axs[1].legend(**legend)
    for a in axs:
        a.grid(True, lw=0.3, alpha=0.5)
    if len(t):
        axs[-1].set_xlim(t[0], t[-1])
    within = report.get("within")
    verdict = (
        "within tolerance"
        if within
        else "OUTSIDE tolerance: " + "; ".join(report.get("failures") or [])
        if within is not None
        else ""
    )
    spec = _perturbation_spec(report.get("perturbation"))
    sub = (
        f"goal error {_num(report.get('pos_err_final'), 1e3)} mm / "
        f"{_num(report.get('rot_err_final_deg'))} deg (max {_num(report.get('pos_err_max'), 1e3)}"
        f" mm / {_num(report.get('rot_err_max_deg'))} deg); normal forces "
        f"{_num(report.get('force_err_median'), 100, '.2f')} % median"
    )
    font_px = _font_points() * fig.get_dpi() / 72
    chars = max(40, int(size[0] / (0.6 * font_px)))
    title = "\n".join(
        textwrap.fill(line, chars)
        for line in (
            "Replay in MuJoCo against the plan" + (f" (perturbation {spec})" if spec else ""),
            verdict,
            sub,
        )
        if line
    )
    fig.suptitle(title, fontsize="medium", y=1 - 0.6 * font_px / size[1], va="top")
    # the axes below the title's lines and the mode labels above the first panel
    fig.subplots_adjust(top=1 - (1.25 * (title.count("\n") + 1) + 2.2) * font_px / size[1])
    _save(fig, path, dpi)


def _font_points() -> float:
    """The size of rc's 'medium' font [pt]."""
    import matplotlib

    return float(matplotlib.rcParams["font.size"])
