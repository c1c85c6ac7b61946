"""The hand figure of a plan, ``hand.png`` (Fig. 10): the hand and the object at the start, at
each subgoal on the path (or, on a long path, at every switch and evenly spaced others) and at
the goal, with the contacts coloured by mode and the finger forces on the object as arrows.

A finger lifted on a regrasp edge is drawn as such: its plate translucent, its contact (at the
edge's ends only) grey and without a force arrow (docs/views.md, "Lifted fingers")."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..io.plan import Plan
from .plotting import equal_3d, new_figure, save_png
from .views import (
    LINK_COLOR,
    MODE_COLORS,
    PATH_COLOR,
    HandTrack,
    TreeView,
    arrow_length,
    finger_color,
    force_scale,
    mode_names,
    node_samples,
    object_grid,
    sample_lifted,
    sample_modes,
    shown_contacts,
    snapshot_nodes,
    summary_lines,
)


def _box_faces(center, rot, half):
    s = np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64
    )
    V = center + (s * half) @ rot.T
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [V[list(f)] for f in idx]


def _ellipsoid_wire(ax, center, rot, radii, color="#c8a060", exponent: float = 2.0):
    W = object_grid(radii, exponent) @ rot.T + center
    ax.plot_wireframe(W[..., 0], W[..., 1], W[..., 2], color=color, lw=0.45, alpha=0.7)


@dataclasses.dataclass(frozen=True)
class _Snapshots:
    """The hand figure's snapshots of a plan (K samples, E edges, F fingers): ``seq`` (E,) the
    edges' mode names, ``ks`` (E + 1,) the sample of each node on the path (start, subgoals,
    goal), ``sel`` the nodes shown (:func:`~.views.snapshot_nodes`), ``names`` (E + 1,) their
    titles; ``letters`` (K,) the mode names per sample, ``radii (3,)`` the object's semi-axes
    and ``exponent`` its exponent, ``scale`` the force arrows' length per newton [m/N]; ``lifted (K, F)`` bool, the fingers
    lifted per sample."""

    plan: Plan
    ht: HandTrack
    seq: list[str]
    ks: list[int]
    sel: list[int]
    names: list[str]
    letters: list[str]
    radii: np.ndarray
    exponent: float
    scale: float
    lifted: np.ndarray


def _snapshots(plan: Plan, tv: TreeView, ht: HandTrack, radii, exponent) -> _Snapshots:
    seq = mode_names(plan.edges.mode)
    E = len(seq)
    subgoals = [
        f"subgoal {tv.path[e]}" if tv.from_meta and len(tv.path) == E else f"subgoal {e}"
        for e in range(1, E)
    ]
    return _Snapshots(
        plan=plan,
        ht=ht,
        seq=seq,
        ks=node_samples(plan),
        sel=snapshot_nodes(seq),
        names=["start"] + subgoals + ["goal"],
        letters=mode_names(sample_modes(plan)),
        radii=radii,
        exponent=float(exponent),
        scale=force_scale(plan.samples.contact_force, arrow_length(plan)),
        lifted=sample_lifted(plan),
    )


def write_hand_figure(
    plan: Plan, tv, ht: HandTrack, radii, size, dpi, path: Path, exponent: float = 2.0
) -> None:
    """``hand.png`` of ``plan`` at ``size`` pixels (module docstring): ``tv`` its tree view,
    ``ht`` its hand at every sample, ``radii (3,)`` the object's semi-axes, ``exponent`` its exponent."""
    s = _snapshots(plan, tv, ht, radii, exponent)
    E, n = len(s.seq), len(s.sel)
    w, h = size
    ncols = max(1, min(n + 1, round(math.sqrt((n + 1) * w / h))))
    nrows = math.ceil((n + 1) / ncols)
    fig = new_figure(size, dpi)
    pts = _snapshot_extent(s)
    gs = fig.add_gridspec(
        nrows, ncols, left=0.0, right=1.0, bottom=0.0, top=0.88, wspace=0.0, hspace=0.12
    )
    for slot, node in enumerate(s.sel):
        ax = fig.add_subplot(gs[slot // ncols, slot % ncols], projection="3d")
        _draw_snapshot(ax, s, s.ks[node], pts)
        _snapshot_title(ax, s, node)
    # legend panel
    ax = fig.add_subplot(gs[n // ncols, n % ncols]) if n < nrows * ncols else None
    handles = _hand_handles(plan.samples.contact_point.shape[1], s.scale, bool(s.lifted.any()))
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
        + summary_lines(plan, tv)[1],
        fontsize="medium",
    )
    save_png(fig, path, dpi)


def _snapshot_extent(s: _Snapshots) -> np.ndarray:
    """The points every snapshot's limits hold: the hand, the object's extremes along its axes
    and the force arrows' tails over every snapshot, and the palm origin."""
    plan, ht = s.plan, s.ht
    c, f = plan.samples.contact_point, plan.samples.contact_force
    ks_sel = [s.ks[node] for node in s.sel]
    parts = [ht.skeleton[ks_sel].reshape(-1, 3), ht.plate_center[ks_sel].reshape(-1, 3)]
    for k in ks_sel:
        parts.append(plan.samples.object_pos[k] + np.diag(s.radii) @ plan.samples.object_rot[k].T)
        parts.append(plan.samples.object_pos[k] - np.diag(s.radii) @ plan.samples.object_rot[k].T)
        tails = c[k] - s.scale * f[k]
        parts.append(tails[np.all(np.isfinite(tails), axis=1)])  # not a lifted finger's NaN
    return np.concatenate(parts + [np.zeros((1, 3))])


def _draw_snapshot(ax, s: _Snapshots, k: int, pts: np.ndarray) -> None:
    """Sample ``k``: links and plates (a lifted finger's translucent), each finger's skeleton,
    the object, the contacts coloured by mode with the forces on the object (a lifted finger's
    contact only where it is finite, never an arrow), the palm origin; limits holding ``pts``."""
    from matplotlib.colors import to_rgba
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    plan, ht = s.plan, s.ht
    c, f = plan.samples.contact_point, plan.samples.contact_force
    F = c.shape[1]
    ax.computed_zorder = False  # draw in order: hand, object, then contacts and forces on top
    polys, cols = [], []
    for b in range(ht.box_half.shape[0]):
        polys += _box_faces(ht.box_center[k, b], ht.box_rot[k, b], ht.box_half[b])
        cols += [to_rgba(LINK_COLOR, 0.9)] * 6
    for i in range(F):
        if ht.plate_round.size and ht.plate_round[i]:  # a round tip: its sphere, below
            continue
        polys += _box_faces(ht.plate_center[k, i], ht.plate_rot[k, i], ht.plate_half[i])
        cols += [to_rgba(finger_color(i), 0.25 if s.lifted[k, i] else 0.9)] * 6
    for tip in (int(x) for x in np.flatnonzero(ht.plate_round)):
        r, c_tip, R_tip = ht.plate_half[tip, 0], ht.plate_center[k, tip], ht.plate_rot[k, tip]
        _ellipsoid_wire(ax, c_tip, R_tip, (r, r, r), finger_color(tip))
    ax.add_collection3d(
        Poly3DCollection(polys, facecolors=cols, edgecolors="#333333", linewidths=0.3)
    )
    for i in range(F):
        ax.plot(*ht.skeleton[k, i].T, color="#333333", lw=0.8)
    pos, rot = plan.samples.object_pos[k], plan.samples.object_rot[k]
    _ellipsoid_wire(ax, pos, rot, s.radii, exponent=s.exponent)
    dot, arrow = shown_contacts(c[k], s.lifted[k])
    mc = np.array([MODE_COLORS[ch] for ch in s.letters[k]])
    if dot.any():
        pts_k = c[k, dot].T
        style = dict(edgecolors="k", linewidths=0.5, depthshade=False, zorder=6)
        ax.scatter(*pts_k, s=28, color=mc[dot], **style)
    if arrow.any():
        v = s.scale * f[k, arrow]
        o = c[k, arrow] - v
        ax.quiver(*o.T, *v.T, color=list(mc[arrow]), lw=1.6, arrow_length_ratio=0.25)
    ax.scatter([0], [0], [0], s=20, color="k", marker="s", depthshade=False)
    equal_3d(ax, pts, pad=0.0)
    ax.set_box_aspect((1, 1, 1), zoom=1.45)
    ax.view_init(elev=18, azim=-62)
    ax.set_axis_off()


def _snapshot_title(ax, s: _Snapshots, node: int) -> None:
    """The node's name, time and the modes into and out of it (red at a switch)."""
    E = len(s.seq)
    into = s.seq[node - 1] if node > 0 else None
    out = s.seq[node] if node < E else None
    if into and out:
        modes = f"{into} → {out}" + ("  (switch)" if into != out else "")
    else:
        modes = f"out by {out}" if out else f"in by {into}"
    switch = into and out and into != out
    ax.set_title(
        f"{s.names[node]}, t = {float(s.plan.samples.t[s.ks[node]]):.2f} s\n{modes}",
        fontsize="small",
        color=PATH_COLOR if switch else "k",
        pad=0,
    )


def _hand_handles(F: int, scale: float, lifted: bool = False) -> list:
    """The hand figure's legend; ``lifted``: the plan lifts a finger (its entries too)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    extra = []
    if lifted:
        extra = [
            Patch(
                facecolor="#bbbbbb", alpha=0.35, edgecolor="#333333", label="lifted finger's plate"
            ),
            Line2D(
                [],
                [],
                marker="o",
                ls="",
                color=MODE_COLORS["F"],
                mec="k",
                label="lifted finger: where it leaves, touches down",
            ),
        ]
    return [
        Line2D([], [], color=LINK_COLOR, lw=6, label="links (URDF visual boxes)"),
        *[
            Line2D(
                [],
                [],
                color=finger_color(i),
                lw=6,
                label=f"plate of finger {i + 1}",
            )
            for i in range(F)
        ],
        Line2D([], [], color="#c8a060", lw=1, label="object"),
        Line2D([], [], marker="o", ls="", color=MODE_COLORS["R"], mec="k", label="rolling contact"),
        Line2D([], [], marker="o", ls="", color=MODE_COLORS["S"], mec="k", label="sliding contact"),
        *extra,
        Line2D(
            [], [], color="k", lw=1.6, label=f"finger force on object, {scale * 100:g} cm per N"
        ),
        Line2D([], [], marker="s", ls="", color="k", label="palm origin"),
    ]
