"""The static figures of a plan (``jaxmanip figures``; matplotlib, Agg, imported when drawing):
``tree.png`` (Fig. 8), ``gauss.png`` (Fig. 9), ``hand.png`` (Fig. 10: snapshots at the start,
each subgoal on the path and the goal) and ``timeseries.png``; and what every figure of the
package shares (the matplotlib check, sizes, atomic PNG writes, the per-edge plot).

A finger lifted on a regrasp edge (mode letter F) is drawn as such: its plate translucent, its
contact (at the edge's ends only: NaN in between) grey and without a force arrow, its mode bar
grey, its normal and tangential forces 0 on that edge."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..errors import JaxmanipError, writable_folder
from ..io.files import atomic_path
from ..io.planfile import as_plan
from .views import (
    AXIS_COLORS,
    DEFAULT_DPI,
    DEFAULT_SIZE,
    GOAL_COLOR,
    LINK_COLOR,
    MODE_COLORS,
    MODE_LABELS,
    PATH_COLOR,
    TREE_MODE_COLORS,
    HandTrack,
    TreeView,
    finger_color,
    force_scale,
    mode_names,
    model_and_cfg,
    node_samples,
    normal_tangential,
    plan_hand_track,
    reason_color,
    sample_lifted,
    sample_modes,
    shown_contacts,
    snapshot_nodes,
    summary_lines,
    tree_view,
)

# ----------------------------------------------------------------------------- shared

# a legend to the right of its axes, its top at theirs
SIDE_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small", frameon=False)
_MM = 1000.0  # m -> mm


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


def figure_rc(size, dpi: int) -> tuple[dict, tuple[int, int]]:
    """``(rc, (w, h))``: matplotlib rc settings whose fonts scale with the figure's size against
    :data:`DEFAULT_SIZE`, and the size checked (:func:`figure_size`)."""
    w, h = figure_size(size)
    scale = min(w / DEFAULT_SIZE[0], h / DEFAULT_SIZE[1])
    rc = {"font.size": max(5.0, 10.0 * scale), "axes.titlesize": "medium", "savefig.dpi": dpi}
    return rc, (w, h)


def new_figure(size, dpi):
    from matplotlib.figure import Figure

    w, h = size
    return Figure(figsize=(w / dpi, h / dpi), dpi=dpi)


def save_png(fig, path: Path, dpi: int) -> None:
    """Write ``fig`` to ``path`` atomically (a temporary file beside it, then a rename)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")


def plot_per_edge(ax, t, edge, y, **kw) -> None:
    """``y`` over ``t``, each edge's samples on their own line, so that the jumps at the nodes
    are not joined by a slanted line; the first edge's line carries ``kw``'s label."""
    for n, e in enumerate(np.unique(edge)):
        idx = edge == e
        ax.plot(t[idx], y[idx], **(kw if n == 0 else {**kw, "label": None}))


def edge_spans(t, edge, E: int) -> dict[int, tuple[float, float]]:
    """Edge -> (``t`` at its first sample, at its last), for the edges ``0 .. E - 1`` that have
    samples (``edge (K,)`` the edge of each sample), in edge order."""
    spans = {}
    for e in range(E):
        idx = np.nonzero(edge == e)[0]
        if len(idx):
            spans[e] = (float(t[idx[0]]), float(t[idx[-1]]))
    return spans


def finger_handles(F: int, lw: float) -> list:
    """Legend lines ``finger 1 .. F`` in the finger colours."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], color=finger_color(i), lw=lw, label=f"finger {i + 1}") for i in range(F)]


def _equal_3d(ax, pts: np.ndarray, pad: float = 0.05) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * (1 + pad)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))


# ----------------------------------------------------------------------------- the figures


def _tree_figure(plan, tv: TreeView, size, dpi, path: Path) -> None:
    from matplotlib.lines import Line2D

    fig = new_figure(size, dpi)
    ax = fig.add_axes((-0.02, 0.06, 0.78, 0.83), projection="3d")
    P = tv.pos * _MM
    G = tv.goal_pos * _MM
    _draw_tree_lines(ax, tv, P, G)
    handles = _draw_tree_nodes(ax, tv, P, G)
    handles += _draw_rejected(ax, tv)
    handles.append(Line2D([], [], color="#8a8a8a", lw=1, label="tree edge"))
    allp = np.concatenate(
        [P, G[None]] + ([np.stack([r.pos for r in tv.rejected]) * _MM] if tv.rejected else [])
    )
    _label_tree_nodes(ax, tv, P, G, span=float(np.max(np.ptp(allp, axis=0))) or 1.0)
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
    lines = summary_lines(plan, tv)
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
    save_png(fig, path, dpi)


def _draw_tree_lines(ax, tv: TreeView, P, G) -> None:
    """The tree edges, each rejected candidate's line from its node (dotted), the path to the
    goal; ``P (n, 3)`` the nodes and ``G (3,)`` the goal [mm]."""
    for a, b in tv.edges:
        ax.plot(*np.stack([P[a], P[b]]).T, color="#8a8a8a", lw=1.0, zorder=1)
    for r in tv.rejected:
        col = reason_color(r.reason)
        ax.plot(*np.stack([P[r.near], r.pos * _MM]).T, color=col, alpha=0.35, lw=0.7, ls=":")
    path_pts = np.concatenate([P[tv.path], G[None]])
    ax.plot(*path_pts.T, color=PATH_COLOR, lw=3.0, zorder=3)


def _draw_tree_nodes(ax, tv: TreeView, P, G) -> list:
    """The nodes coloured by the mode of the edge into them, node 0, rings on the path's nodes,
    the goal; their legend handles."""
    from matplotlib.lines import Line2D

    modes = sorted({m for m in tv.node_mode if m}) or []
    mcol = {m: TREE_MODE_COLORS[i % len(TREE_MODE_COLORS)] for i, m in enumerate(modes)}
    handles = []
    for m in modes:
        idx = [k for k, mk in enumerate(tv.node_mode) if mk == m]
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
    return handles


def _draw_rejected(ax, tv: TreeView) -> list:
    """The rejected candidates, a cross coloured by the reason shown; their legend handles."""
    from matplotlib.lines import Line2D

    handles = []
    for reason, rs in tv.reasons().items():
        X = np.stack([r.pos for r in rs]) * _MM
        col = reason_color(reason)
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
    return handles


def _label_tree_nodes(ax, tv: TreeView, P, G, span: float) -> None:
    """Every node's label ``"k MODE"`` (the path's in bold) and the goal's, offset by 1.5 % of
    the drawing's ``span`` [mm]."""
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
    fig = new_figure(size, dpi)
    R_k = np.asarray(plan["object_rot"], dtype=np.float64)
    path_rot = np.concatenate([tv.rot[tv.path], tv.goal_rot[None]])
    labs = [str(k) for k in tv.path] + ["goal"]
    _gauss_sphere(fig, tv, R_k, path_rot)
    for i in range(3):
        _gauss_closeup(fig, i, tv, R_k, path_rot, labs)
    fig.legend(
        handles=_gauss_handles(),
        loc="center right",
        bbox_to_anchor=(0.998, 0.5),
        fontsize="x-small",
        frameon=False,
    )
    fig.suptitle(
        "Orientation Gauss map (Fig. 9): principal axes of every subgoal's rotation on the unit "
        "sphere\n" + summary_lines(plan, tv)[1],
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
    save_png(fig, path, dpi)


def _gauss_sphere(fig, tv: TreeView, R_k, path_rot) -> None:
    """The whole sphere, on the left: every node's axes, the path's axes along the plan (``R_k
    (K, 3, 3)``) and at its nodes (``path_rot``, the goal last), the palm frame's axes."""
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


def _azimuthal(V, e, ea, eb) -> np.ndarray:
    """Unit vectors ``V (..., 3)`` -> ``(N, 2)`` [deg]: the azimuthal equidistant map about
    ``e``, in the plane of ``ea`` and ``eb`` (the angle from ``e`` along the direction)."""
    V = np.asarray(V).reshape(-1, 3)
    c = np.clip(V @ e, -1.0, 1.0)
    th = np.degrees(np.arccos(c))
    d = V - c[:, None] * e
    nd = np.linalg.norm(d, axis=1)
    nd = np.where(nd > 1e-12, nd, 1.0)
    return np.stack([(d @ ea) / nd * th, (d @ eb) / nd * th], axis=1)


def _gauss_closeup(fig, i: int, tv: TreeView, R_k, path_rot, labs: list[str]) -> None:
    """A close-up of axis ``i``: its points in an azimuthal equidistant map about its initial
    direction, the path's nodes labelled ``labs``."""
    R0 = tv.rot[0]
    a = fig.add_axes((0.6, 0.66 - 0.31 * i, 0.2, 0.25))
    frame = (R0[:, i], R0[:, (i + 1) % 3], R0[:, (i + 2) % 3])
    col = AXIS_COLORS[i]
    a.scatter(*_azimuthal(tv.rot[:, :, i], *frame).T, s=22, color=col, alpha=0.45, lw=0)
    a.plot(*_azimuthal(R_k[:, :, i], *frame).T, color=col, lw=1.8)
    P = _azimuthal(path_rot[:, :, i], *frame)
    a.scatter(*P[:-1].T, s=40, color=col, edgecolors="k", linewidths=0.7, zorder=4)
    a.scatter(*P[-1], s=160, color=GOAL_COLOR, marker="*", edgecolors="k", linewidths=0.7, zorder=5)
    for j, lab in enumerate(labs):
        a.annotate(lab, P[j], xytext=(4, 3), textcoords="offset points", fontsize="x-small")
    a.set_aspect("equal", adjustable="datalim")
    a.axhline(0, color="#cccccc", lw=0.6, zorder=0)
    a.axvline(0, color="#cccccc", lw=0.6, zorder=0)
    xyz = "xyz"
    a.set_xlabel(f"toward {xyz[(i + 1) % 3]}$_0$ [deg]", fontsize="x-small", labelpad=1)
    a.set_ylabel(f"toward {xyz[(i + 2) % 3]}$_0$ [deg]", fontsize="x-small", labelpad=1)
    a.set_title(
        f"object {xyz[i]} axis about its start {xyz[i]}$_0$", fontsize="small", color=col, pad=3
    )
    a.tick_params(labelsize="x-small")
    a.grid(True, lw=0.3, alpha=0.5)


def _gauss_handles() -> list:
    from matplotlib.lines import Line2D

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
    return handles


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


@dataclasses.dataclass(frozen=True)
class _Snapshots:
    """The hand figure's snapshots of a plan (K samples, E edges, F fingers): ``seq`` (E,) the
    edges' mode names, ``ks`` (E + 1,) the sample of each node on the path (start, subgoals,
    goal), ``sel`` the nodes shown (:func:`~.views.snapshot_nodes`), ``names`` (E + 1,) their
    titles; ``letters`` (K,) the mode names per sample, ``radii (3,)`` the object's semi-axes,
    ``scale`` the force arrows' length per newton [m/N]; ``lifted (K, F)`` bool, the fingers
    lifted per sample."""

    plan: dict
    ht: HandTrack
    seq: list[str]
    ks: list[int]
    sel: list[int]
    names: list[str]
    letters: list[str]
    radii: np.ndarray
    scale: float
    lifted: np.ndarray


def _snapshots(plan, tv: TreeView, ht: HandTrack, radii) -> _Snapshots:
    seq = mode_names(plan["mode"])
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
        scale=force_scale(plan["contact_force"]),
        lifted=sample_lifted(plan),
    )


def _hand_figure(plan, tv, ht: HandTrack, radii, size, dpi, path: Path) -> None:
    s = _snapshots(plan, tv, ht, radii)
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
    handles = _hand_handles(plan["contact_point"].shape[1], s.scale, bool(s.lifted.any()))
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
    c, f = plan["contact_point"], plan["contact_force"]
    ks_sel = [s.ks[node] for node in s.sel]
    parts = [ht.skeleton[ks_sel].reshape(-1, 3), ht.plate_center[ks_sel].reshape(-1, 3)]
    for k in ks_sel:
        parts.append(plan["object_pos"][k] + np.diag(s.radii) @ plan["object_rot"][k].T)
        parts.append(plan["object_pos"][k] - np.diag(s.radii) @ plan["object_rot"][k].T)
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
    c, f = plan["contact_point"], plan["contact_force"]
    F = c.shape[1]
    ax.computed_zorder = False  # draw in order: hand, object, then contacts and forces on top
    polys, cols = [], []
    for b in range(ht.box_half.shape[0]):
        polys += _box_faces(ht.box_center[k, b], ht.box_rot[k, b], ht.box_half[b])
        cols += [to_rgba(LINK_COLOR, 0.9)] * 6
    for i in range(F):
        polys += _box_faces(ht.plate_center[k, i], ht.plate_rot[k, i], ht.plate_half[i])
        cols += [to_rgba(finger_color(i), 0.25 if s.lifted[k, i] else 0.9)] * 6
    ax.add_collection3d(
        Poly3DCollection(polys, facecolors=cols, edgecolors="#333333", linewidths=0.3)
    )
    for i in range(F):
        ax.plot(*ht.skeleton[k, i].T, color="#333333", lw=0.8)
    _ellipsoid_wire(ax, plan["object_pos"][k], plan["object_rot"][k], s.radii)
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
    _equal_3d(ax, pts, pad=0.0)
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
        f"{s.names[node]}, t = {float(s.plan['t'][s.ks[node]]):.2f} s\n{modes}",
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
        Line2D([], [], color="#c8a060", lw=1, label="object (ellipsoid)"),
        Line2D([], [], marker="o", ls="", color=MODE_COLORS["R"], mec="k", label="rolling contact"),
        Line2D([], [], marker="o", ls="", color=MODE_COLORS["S"], mec="k", label="sliding contact"),
        *extra,
        Line2D(
            [], [], color="k", lw=1.6, label=f"finger force on object, {scale * 100:g} cm per N"
        ),
        Line2D([], [], marker="s", ls="", color="k", label="palm origin"),
    ]


def _timeseries_figure(plan, tv, model, size, dpi, path: Path) -> None:
    t = np.asarray(plan["t"], dtype=np.float64)
    fn, ft = normal_tangential(plan["contact_force"], plan["contact_normal"])
    mode = np.asarray(plan["mode"])
    edge = np.asarray(plan["edge"])
    fig = new_figure(size, dpi)
    axs = fig.subplots(4, 1, sharex=True, gridspec_kw=dict(height_ratios=[3, 2, 2, 1.2]))
    fig.subplots_adjust(left=0.08, right=0.8, top=0.93, bottom=0.07, hspace=0.12)
    _plot_torques(axs[0], plan, model, t, edge)
    for i in range(fn.shape[1]):
        col = finger_color(i)
        plot_per_edge(axs[1], t, edge, fn[:, i], color=col, lw=1.5, label=f"finger {i + 1}")
        plot_per_edge(axs[2], t, edge, ft[:, i], color=col, lw=1.5, label=f"finger {i + 1}")
    axs[1].set_ylabel("normal force [N]")
    axs[1].legend(**SIDE_LEGEND)
    axs[2].set_ylabel("tangential |f_t| [N]")
    _plot_modes(axs[3], edge_spans(t, edge, mode.shape[0]), mode_names(mode), mode.shape[1])
    for k in node_samples(plan)[1:-1]:
        for a in axs:
            a.axvline(t[k], color="#bbbbbb", lw=0.8, ls=":")
    for a in axs[:3]:
        a.grid(True, lw=0.3, alpha=0.5)
    axs[-1].set_xlim(t[0], t[-1])
    fig.suptitle(
        "Torques, contact forces and modes along the plan\n" + summary_lines(plan, tv)[1],
        fontsize="medium",
    )
    save_png(fig, path, dpi)


def _plot_torques(ax, plan, model, t, edge) -> None:
    """Every joint's torque (coloured by finger, styled by its place in the finger) and the
    effort limits."""
    tau = np.asarray(plan["tau"], dtype=np.float64)
    finger_of = {j: i for i, ch in enumerate(model.finger_joints) for j in ch}
    pos_in = {j: p for ch in model.finger_joints for p, j in enumerate(ch)}
    styles = ["-", "--", ":", "-."]
    for j, name in enumerate(model.joint_names):
        plot_per_edge(
            ax,
            t,
            edge,
            tau[:, j],
            color=finger_color(finger_of.get(j, 0)),
            ls=styles[pos_in.get(j, 0) % 4],
            lw=1.3,
            label=name,
        )
    eff = np.asarray(model.effort)
    for n_lim, lim in enumerate(sorted(set(np.round(eff, 9).tolist()))):
        for sgn in (1, -1):
            label = "effort limits" if n_lim == 0 and sgn == 1 else None
            ax.axhline(sgn * lim, color="#999999", lw=0.7, ls="--", label=label)
    ax.set_ylabel("joint torque [N m]")
    ax.legend(**SIDE_LEGEND)


def _plot_modes(ax, spans: dict, names: list[str], F: int) -> None:
    """Per finger a bar over each edge's span in the colour of its mode, the edge's mode name
    above."""
    from matplotlib.patches import Patch

    for e, (t0, t1) in spans.items():
        for i in range(F):
            ax.broken_barh([(t0, t1 - t0)], (i + 0.1, 0.8), color=MODE_COLORS[names[e][i]])
        ax.text(
            (t0 + t1) / 2,
            F + 0.15,
            names[e],
            ha="center",
            va="bottom",
            fontsize="x-small",
        )
    ax.set_ylim(0, F + 0.9)
    ax.set_yticks(np.arange(F) + 0.5, [f"finger {i + 1}" for i in range(F)], fontsize="x-small")
    ax.set_xlabel("t [s]")
    shown = ["R", "S"] + (["F"] if any("F" in name for name in names) else [])
    ax.legend(
        handles=[Patch(color=MODE_COLORS[ch], label=MODE_LABELS[ch]) for ch in shown],
        **SIDE_LEGEND,
    )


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
    rc, (w, h) = figure_rc(size, dpi)
    out = writable_folder(out_dir, "figures folder")
    cfg, model = model_and_cfg(plan, model, cfg)
    tv = tree_view(plan)
    ht = plan_hand_track(plan, model)
    radii = np.asarray(cfg.object.radii, dtype=np.float64)
    paths = {name: out / f"{name}.png" for name in ("tree", "gauss", "hand", "timeseries")}
    with matplotlib.rc_context(rc):
        _tree_figure(plan, tv, (w, h), dpi, paths["tree"])
        _gauss_figure(plan, tv, (w, h), dpi, paths["gauss"])
        _hand_figure(plan, tv, ht, radii, (w, h), dpi, paths["hand"])
        _timeseries_figure(plan, tv, model, (w, h), dpi, paths["timeseries"])
    return paths
