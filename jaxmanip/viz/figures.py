"""The static figures of a plan (``jaxmanip figures``; matplotlib, Agg, imported when drawing):
:func:`write_figures` writes ``tree.png`` (Fig. 8, the explored tree over object positions),
``gauss.png`` (Fig. 9, the orientation Gauss map), ``hand.png`` (Fig. 10, drawn by
:mod:`.hand_figure`) and ``timeseries.png`` (torques, contact forces and modes).

A finger lifted on a regrasp edge (mode letter F) has its mode bar grey and its normal and
tangential forces 0 on that edge (docs/views.md, "Lifted fingers")."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import writable_folder
from ..io.plan import Plan
from ..io.planfile import as_plan
from .hand_figure import write_hand_figure
from .plotting import (
    MM,
    SIDE_LEGEND,
    edge_spans,
    equal_3d,
    figure_rc,
    new_figure,
    plot_per_edge,
    require_matplotlib,
    save_png,
)
from .views import (
    AXIS_COLORS,
    DEFAULT_DPI,
    DEFAULT_SIZE,
    GOAL_COLOR,
    MODE_COLORS,
    MODE_LABELS,
    PATH_COLOR,
    TREE_MODE_COLORS,
    TreeView,
    finger_color,
    mode_names,
    model_and_cfg,
    node_samples,
    normal_tangential,
    plan_hand_track,
    reason_color,
    summary_lines,
    tree_view,
)


def _tree_figure(plan: Plan, tv: TreeView, size, dpi, path: Path) -> None:
    from matplotlib.lines import Line2D

    fig = new_figure(size, dpi)
    ax = fig.add_axes((-0.02, 0.06, 0.78, 0.83), projection="3d")
    P = tv.pos * MM
    G = tv.goal_pos * MM
    _draw_tree_lines(ax, tv, P, G)
    handles = _draw_tree_nodes(ax, tv, P, G)
    handles += _draw_rejected(ax, tv)
    handles.append(Line2D([], [], color="#8a8a8a", lw=1, label="tree edge"))
    allp = np.concatenate(
        [P, G[None]] + ([np.stack([r.pos for r in tv.rejected]) * MM] if tv.rejected else [])
    )
    _label_tree_nodes(ax, tv, P, G, span=float(np.max(np.ptp(allp, axis=0))) or 1.0)
    equal_3d(ax, allp, pad=0.08)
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
        ax.plot(*np.stack([P[r.near], r.pos * MM]).T, color=col, alpha=0.35, lw=0.7, ls=":")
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
        X = np.stack([r.pos for r in rs]) * MM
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


def _gauss_figure(plan: Plan, tv: TreeView, size, dpi, path: Path) -> None:
    fig = new_figure(size, dpi)
    R_k = np.asarray(plan.samples.object_rot, dtype=np.float64)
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


def _timeseries_figure(plan: Plan, tv, model, size, dpi, path: Path) -> None:
    t = np.asarray(plan.samples.t, dtype=np.float64)
    fn, ft = normal_tangential(plan.samples.contact_force, plan.samples.contact_normal)
    mode = np.asarray(plan.edges.mode)
    edge = np.asarray(plan.samples.edge)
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


def _plot_torques(ax, plan: Plan, model, t, edge) -> None:
    """Every joint's torque (coloured by finger, styled by its place in the finger) and the
    effort limits."""
    tau = np.asarray(plan.samples.tau, dtype=np.float64)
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
        e = float(cfg.object.exponent)
        write_hand_figure(plan, tv, ht, radii, (w, h), dpi, paths["hand"], exponent=e)
        _timeseries_figure(plan, tv, model, (w, h), dpi, paths["timeseries"])
    return paths
