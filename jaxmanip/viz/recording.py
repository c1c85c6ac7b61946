"""The rerun recording of a plan (``jaxmanip show``): the tree, the Gauss map, the hand and the
object along the plan, and the plots; plus the recording stream every recording here writes
through (atomically, or to a spawned viewer).

Rerun entity paths of :func:`record_plan` (palm frame {U}, metres, z up; two timelines:
``time``, the plan's ``t`` as a duration in seconds, and ``sample``, the sample index ``k``; a
node between two edges has two samples at one ``time``)::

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
  world/hand/palm                   Points3D, the palm origin                            static
  world/hand/links                  Boxes3D, the URDF visual boxes of the non-plate links animated
  world/hand/plates                 Boxes3D, one plate per finger, labels "f1"; a lifted animated
                                    finger's translucent, labelled "f2 lifted"
  world/hand/skeleton               LineStrips3D, joint origins to plate tip per finger  animated
  world/object                      Ellipsoids3D, the object (half_sizes, quaternion)    animated
  world/object/trail                LineStrips3D, the object centre over the plan        static
  world/contacts/points             Points3D, labels "f1 R" (R rolling / S sliding), a   animated
                                    lifted finger's "f2 lifted" at its edge's ends only
  world/contacts/forces             Arrows3D, force of each finger on the object (none   animated
                                    for a lifted finger)
  plots/tau/<joint>                 Scalars [N m], URDF joint names
  plots/normal_force/<finger>       Scalars [N], f . n (n into the object); fingers f1, f2, ...
  plots/tangential_force/<finger>   Scalars [N], |f - (f . n) n|
  plots/mode/<finger>               Scalars, 0 rolling, 1 sliding, 2 lifted
  plots/sliding                     Scalars, the number of sliding contacts
  plots/lifted                      Scalars, the number of lifted fingers

A lifted finger (a regrasp edge: mode letter F) is drawn as such: its plate translucent and
labelled "lifted", its contact point only at the edge's ends, never a force arrow, its normal and
tangential forces 0 (docs/views.md, "Lifted fingers").

The recording carries a default blueprint: the hand view, the tree and Gauss views, and the
plots.
"""

from __future__ import annotations

import contextlib
import dataclasses

import numpy as np

from ..errors import JaxmanipError
from ..io.files import atomic_path
from ..io.plan import Plan
from ..io.planfile import as_plan
from .views import (
    AXIS_COLORS,
    GOAL_COLOR,
    LIFTED_ALPHA,
    LINK_COLOR,
    MODE_COLORS,
    MODE_LABELS,
    PATH_COLOR,
    HandTrack,
    TreeView,
    arrow_length,
    finger_color,
    finger_names,
    force_scale,
    mode_names,
    model_and_cfg,
    normal_tangential,
    object_grid,
    plan_hand_track,
    quat_xyzw,
    reason_color,
    rot_from_wxyz,
    sample_lifted,
    sample_modes,
    shown_contacts,
    summary_lines,
    tree_view,
)

OBJECT_RGB = (200, 170, 120)  # the object's wireframe


class ViewerUnavailable(JaxmanipError):
    """The rerun viewer could not be spawned."""


def rgb(hex_color: str) -> list[int]:
    h = hex_color.lstrip("#")
    return [int(h[i : i + 2], 16) for i in (0, 2, 4)]


def entity(name: str) -> str:
    """``name`` as one entity-path part (characters other than letters, digits, ``-_`` -> ``_``)."""
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name) or "_"


@contextlib.contextmanager
def recording_stream(application_id: str, path=None, *, blueprint=None, label=None):
    """A rerun ``RecordingStream`` (no log time, no ticks) that writes ``path`` atomically (a
    temporary file beside it, renamed when the block ends without error, removed otherwise), or,
    with ``path=None``, streams to a newly spawned viewer (:class:`ViewerUnavailable` when it
    cannot start). ``label`` names the path in errors."""
    import rerun as rr

    rec = rr.RecordingStream(application_id, send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    with contextlib.ExitStack() as stack:
        if path is None:
            try:
                rec.spawn(default_blueprint=blueprint)
            except Exception as e:  # the viewer binary missing, no display, ...
                raise ViewerUnavailable(str(e)) from None
        else:
            tmp = stack.enter_context(atomic_path(path, label=label))
            rec.save(str(tmp), default_blueprint=blueprint)
        try:
            yield rec
            rec.flush()
        finally:
            rec.disconnect()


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
                rrb.TimeSeriesView(name="Mode (1 = sliding, 2 = lifted)", origin="/plots/mode"),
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

    ``plan``: a plan file path or the arrays dict (:func:`~jaxmanip.io.planfile.read_plan`,
    :func:`~jaxmanip.io.planfile.plan_arrays`); or pass ``result`` (a successful
    :class:`~jaxmanip.planning.tree.PlanResult`) with ``cfg`` and ``model`` to record one just planned.
    Returns counts: ``nodes``, ``tree_edges``, ``rejected``, ``frames`` (samples), ``times``
    (distinct time points), ``path`` (the recording's path or None).
    """
    if result is not None:
        from ..io.planfile import plan_arrays

        if cfg is None or model is None:
            raise ValueError("record_plan(result=...) needs cfg and model")
        plan = plan_arrays(result, cfg, model)
    if plan is None:
        raise ValueError("record_plan needs a plan (path or arrays) or a result")
    if rrd_path is None and not spawn:
        raise ValueError("record_plan needs rrd_path or spawn=True")
    plan = as_plan(plan)
    cfg, model = model_and_cfg(plan, model, cfg)
    tv = tree_view(plan)
    ht = plan_hand_track(plan, model)

    import rerun as rr

    path = None if spawn else rrd_path
    with recording_stream(application_id, path, blueprint=_blueprint()) as rec:
        counts = _log_plan(rr, rec, plan, cfg, model, tv, ht)
    counts["path"] = None if path is None else str(path)
    return counts


@dataclasses.dataclass(frozen=True)
class _PlanScene:
    """What the steps of a plan's recording share (K samples, F fingers).

    ``t (K,)`` [s]; ``R_k (K, 3, 3)`` the object's rotation at every sample; ``mode_k (K, F)``
    (0 rolling, 1 sliding, 2 lifted), ``lifted (K, F)`` bool, and ``letters`` (K,) its names
    (e.g. ``"RSR"``, ``"RRFR"``); ``fingers`` ``f1, f2, ...``; ``radii (3,)`` the object's
    semi-axes [m] and ``exponent`` its exponent; ``scale`` the force arrows' length per newton [m/N]
    (:func:`~.views.force_scale`).
    """

    plan: Plan
    tv: TreeView
    ht: HandTrack
    t: np.ndarray
    R_k: np.ndarray
    mode_k: np.ndarray
    lifted: np.ndarray
    letters: list[str]
    fingers: list[str]
    radii: np.ndarray
    exponent: float
    scale: float


def _plan_scene(plan: Plan, cfg, tv: TreeView, ht: HandTrack) -> _PlanScene:
    mode_k = sample_modes(plan)
    return _PlanScene(
        plan=plan,
        tv=tv,
        ht=ht,
        t=np.asarray(plan.samples.t, dtype=np.float64),
        R_k=np.asarray(plan.samples.object_rot, dtype=np.float64),
        mode_k=mode_k,
        lifted=sample_lifted(plan),
        letters=mode_names(mode_k),
        fingers=finger_names(plan.samples.contact_point.shape[1]),
        radii=np.asarray(cfg.object.radii, dtype=np.float64),
        exponent=float(cfg.object.exponent),
        scale=force_scale(plan.samples.contact_force, arrow_length(plan)),
    )


def _log_plan(rr, rec, plan: Plan, cfg, model, tv: TreeView, ht: HandTrack) -> dict:
    s = _plan_scene(plan, cfg, tv, ht)
    log_info(rr, rec, _plan_text(s))
    _log_tree(rr, rec, tv)
    _log_gauss(rr, rec, tv, s.R_k)
    rec.log(
        "world/object/trail",
        rr.LineStrips3D([plan.samples.object_pos], radii=0.001, colors=rgb(PATH_COLOR)),
        static=True,
    )
    log_palm(rr, rec)
    _log_plan_frames(rr, rec, s)
    _log_plan_series(rr, rec, s, model)
    return dict(
        nodes=tv.n,
        tree_edges=len(tv.edges),
        rejected=len(tv.rejected),
        frames=len(s.t),
        times=len(np.unique(s.t)),
        force_scale=s.scale,
    )


def _plan_text(s: _PlanScene) -> str:
    """``info``: the summary, what each view shows, the rejection reasons' colour legend."""
    legend = "\n".join(
        f"- <span style='color:{reason_color(r, '#000')}'>&#9679;</span> {r}: {len(v)}"
        for r, v in s.tv.reasons().items()
    )
    return "\n\n".join(
        [
            "# jaxmanip plan",
            "\n".join(f"- {line}" for line in summary_lines(s.plan, s.tv)),
            "## Tree (Fig. 8)\nNodes labelled *k MODE* (k: order added, MODE: contact mode of the "
            "edge into the node); the path in red, the goal in yellow. Rejected candidates "
            "(reason of the most advanced mode, the one that got furthest):\n"
            + (legend or "- none"),
            "## Gauss map (Fig. 9)\nObject x, y, z axes in the palm frame: red, green, blue; "
            "the path's axes traced along the plan.",
            f"## Hand (Fig. 10)\nContacts blue rolling, orange sliding; force arrows end at the "
            f"contact point, {s.scale * 100:g} cm per N. A lifted finger (regrasp edge, mode "
            "letter F): plate translucent and labelled *lifted*, no force arrow, its contact "
            "(grey) only where it leaves and where it touches down.",
        ]
    )


def _log_tree(rr, rec, tv: TreeView) -> None:
    """``world/tree/*`` (Fig. 8), static: nodes, tree edges, the path, the goal, the rejected
    candidates by reason."""
    on_path = set(tv.path)
    rec.log(
        "world/tree/nodes",
        rr.Points3D(
            tv.pos,
            radii=[0.0012 if k in on_path else 0.0008 for k in range(tv.n)],
            colors=[rgb(PATH_COLOR) if k in on_path else [60, 60, 60] for k in range(tv.n)],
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
        rr.LineStrips3D([path_pts], radii=0.0005, colors=rgb(PATH_COLOR), labels=["path"]),
        static=True,
    )
    rec.log(
        "world/tree/goal",
        rr.Points3D(
            tv.goal_pos[None],
            radii=0.0016,
            colors=rgb(GOAL_COLOR),
            labels=[tv.goal_label],
            show_labels=True,
        ),
        static=True,
    )
    for reason, rs in tv.reasons().items():
        rec.log(
            f"world/tree/rejected/{entity(reason)}",
            rr.Points3D(
                np.stack([r.pos for r in rs]),
                radii=0.0007,
                colors=rgb(reason_color(reason)),
                labels=[f"{reason} ({r.mode}, step {r.step}, from node {r.near})" for r in rs],
                show_labels=False,
            ),
            static=True,
        )


def _log_gauss(rr, rec, tv: TreeView, R_k: np.ndarray) -> None:
    """``world/gauss/*`` (Fig. 9), static: the unit sphere, every node's axes, the path's axes
    (traced over the plan's rotations ``R_k (K, 3, 3)``, its nodes labelled)."""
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
    for i, ax in enumerate("xyz"):
        rec.log(
            f"world/gauss/nodes/{ax}",
            rr.Points3D(
                tv.rot[:, :, i],
                radii=0.012,
                colors=rgb(AXIS_COLORS[i]),
                labels=[f"{k} {ax}" for k in range(tv.n)],
                show_labels=False,
            ),
            static=True,
        )
        rec.log(
            f"world/gauss/path/{ax}",
            rr.LineStrips3D([R_k[:, :, i]], radii=0.006, colors=rgb(AXIS_COLORS[i])),
            rr.Points3D(
                path_rot[:, :, i],
                radii=0.025,
                colors=rgb(AXIS_COLORS[i]),
                labels=[str(k) for k in tv.path] + ["goal"],
                show_labels=True,
            ),
            static=True,
        )


def _log_plan_frames(rr, rec, s: _PlanScene) -> None:
    """The animation (Fig. 10), at every sample on both timelines: the object, its axes on the
    Gauss map, the hand, the contacts and forces."""
    plan = s.plan
    q_obj = quat_xyzw(s.R_k)
    c, f = plan.samples.contact_point, plan.samples.contact_force
    dot, arrow = shown_contacts(c, s.lifted)
    for k in range(len(s.t)):
        rec.set_time("sample", sequence=k)
        rec.set_time("time", duration=float(s.t[k]))
        obj = (s.radii, s.exponent)
        log_object(rr, rec, "world/object", obj, plan.samples.object_pos[k], q_obj[k])
        rec.log(
            "world/gauss/current",
            rr.Arrows3D(
                vectors=s.R_k[k].T,
                origins=np.zeros((3, 3)),
                radii=0.008,
                colors=[rgb(col) for col in AXIS_COLORS],
            ),
        )
        log_hand(rr, rec, "world/hand", s.ht, k, s.fingers, lifted=s.lifted[k])
        on = np.nonzero(dot[k])[0]
        log_contacts(
            rr,
            rec,
            "world/contacts",
            c[k, on],
            s.scale * f[k, on],
            [rgb(MODE_COLORS[s.letters[k][i]]) for i in on],
            [contact_label(s.fingers[i], s.letters[k][i]) for i in on],
            [f"{np.linalg.norm(f[k, i]):.2f} N" for i in on],
            arrow=arrow[k, on],
        )


def _log_plan_series(rr, rec, s: _PlanScene, model) -> None:
    """``plots/*`` on both timelines: joint torques, normal and tangential forces, modes, the
    number of sliding contacts."""
    plan, K = s.plan, len(s.t)
    fn, ft = normal_tangential(plan.samples.contact_force, plan.samples.contact_normal)
    times = [rr.TimeColumn("sample", sequence=np.arange(K)), rr.TimeColumn("time", duration=s.t)]
    tau = np.asarray(plan.samples.tau, dtype=np.float64)
    finger_of = {j: i for i, ch in enumerate(model.finger_joints) for j in ch}
    for j, name in enumerate(model.joint_names):
        color = rgb(finger_color(finger_of.get(j, 0)))
        log_series(rr, rec, f"plots/tau/{entity(name)}", times, tau[:, j], name, color)
    for i, fname in enumerate(s.fingers):
        col = rgb(finger_color(i))
        log_series(rr, rec, f"plots/normal_force/{fname}", times, fn[:, i], fname, col)
        log_series(rr, rec, f"plots/tangential_force/{fname}", times, ft[:, i], fname, col)
        mode = s.mode_k[:, i].astype(np.float64)
        log_series(rr, rec, f"plots/mode/{fname}", times, mode, fname, col)
    sliding = np.sum(s.mode_k == 1, axis=1).astype(np.float64)
    log_series(rr, rec, "plots/sliding", times, sliding, "sliding contacts")
    lifted = np.sum(s.lifted, axis=1).astype(np.float64)
    log_series(rr, rec, "plots/lifted", times, lifted, "lifted fingers")


def contact_label(finger: str, letter: str) -> str:
    """A contact's label: ``"f1 R"`` (the finger and its mode letter), ``"f2 lifted"`` for a
    lifted finger (letter F)."""
    return f"{finger} {MODE_LABELS['F']}" if letter == "F" else f"{finger} {letter}"


def log_info(rr, rec, text: str) -> None:
    """``info`` (a markdown TextDocument) and ``world`` (RIGHT_HAND_Z_UP), static."""
    rec.log("info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def log_series(rr, rec, path: str, indexes, values, name: str, color=None) -> None:
    """A time series at ``path``: its line style (``name``, ``color``), static, and ``values``
    (N,) as Scalars at the time columns ``indexes`` (each N long; none when N is 0)."""
    rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
    if len(values):
        rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))


def log_object(
    rr, rec, path: str, obj, center, q_xyzw, color=OBJECT_RGB, line_radius: float = 0.0008
) -> None:
    """``path``: the object ``obj = (radii (3,), exponent)`` at ``center (3,)`` turned by the
    quaternion ``q_xyzw (4,)`` (x, y, z, w), as a wireframe of ``color``: an ellipsoid's, or at
    another exponent the superellipsoid's grid lines (:func:`~.views.object_grid`)."""
    radii, exponent = obj
    if float(exponent) != 2.0:
        q = np.asarray(q_xyzw, np.float64)
        W = object_grid(radii, exponent) @ rot_from_wxyz(np.r_[q[3], q[:3]]).T + center
        strips = list(W) + list(np.swapaxes(W, 0, 1))
        rec.log(path, rr.LineStrips3D(strips, radii=line_radius, colors=[color]))
        return
    rec.log(
        path,
        rr.Ellipsoids3D(
            half_sizes=[radii],
            centers=[center],
            quaternions=[rr.Quaternion(xyzw=q_xyzw)],
            colors=[color],
            line_radii=line_radius,
            fill_mode=rr.components.FillMode.MajorWireframe,
        ),
    )


def log_palm(rr, rec) -> None:
    """``world/hand/palm``: the palm origin, static."""
    rec.log(
        "world/hand/palm",
        rr.Points3D([[0.0, 0.0, 0.0]], radii=0.008, colors=[[60, 60, 60]], labels=["palm {U}"]),
        static=True,
    )


def log_contacts(
    rr,
    rec,
    root: str,
    points,
    arrows,
    colors,
    labels,
    arrow_labels,
    radii=(0.006, 0.002),
    show_labels: bool = True,
    arrow=None,
) -> None:
    """``{root}/points`` (Points3D) and ``{root}/forces``: the force ``arrows`` (scaled to
    metres) ending at the points (Arrows3D, labels hidden); ``radii`` of points and arrows;
    ``arrow`` (n,) bool: the points that get an arrow (default all; a lifted finger none).
    ``colors``: one per point, or one for all."""
    if arrow is not None:
        arrow = np.asarray(arrow, bool)
        pick = lambda xs: [x for x, a in zip(xs, arrow, strict=True) if a]  # noqa: E731
        arrow_colors = pick(colors) if len(colors) == len(arrow) else colors
        a_points, arrows = np.asarray(points)[arrow], np.asarray(arrows)[arrow]
        arrow_labels = pick(arrow_labels)
    else:
        arrow_colors, a_points = colors, points
    rec.log(
        f"{root}/points",
        rr.Points3D(
            points,
            radii=radii[0],
            colors=colors,
            labels=labels,
            show_labels=show_labels,
        ),
    )
    rec.log(
        f"{root}/forces",
        rr.Arrows3D(
            origins=a_points - arrows,
            vectors=arrows,
            radii=radii[1],
            colors=arrow_colors,
            labels=arrow_labels,
            show_labels=False,
        ),
    )


def log_hand(rr, rec, root: str, ht, k: int, fingers, ghost=None, lifted=None) -> None:
    """``{root}/links``, ``{root}/plates``, ``{root}/skeleton`` at sample ``k`` of a
    :class:`~.views.HandTrack`: solid, in the link and finger colours, or with ``ghost`` (an
    RGBA colour) as translucent wireframes of that colour. ``lifted`` (F,) bool: the fingers
    lifted now, whose plates are translucent (alpha :data:`~.views.LIFTED_ALPHA`) and labelled
    ``"f2 lifted"`` (the ghost's are labelled so too, the others not)."""
    fill = rr.components.FillMode.MajorWireframe if ghost else rr.components.FillMode.Solid
    if ht.box_half.size:
        links = (ht.box_half, ht.box_center[k], ht.box_quat[k])
        _log_boxes(rr, rec, f"{root}/links", *links, [ghost or rgb(LINK_COLOR)], fill)
    plates = (ht.plate_half, ht.plate_center[k], ht.plate_quat[k])
    up = np.zeros(len(fingers), bool) if lifted is None else np.asarray(lifted, bool)
    names = [contact_label(f, "F") if up[i] else f for i, f in enumerate(fingers)]
    labels: list[str] | None = names
    if ghost:  # only a lifted finger's label
        colors = [ghost]
        labels = [n if u else "" for n, u in zip(names, up, strict=True)] if up.any() else None
    elif up.any():
        alpha = [LIFTED_ALPHA if u else 255 for u in up]
        colors = [rgb(finger_color(i)) + [alpha[i]] for i in range(len(fingers))]
    else:
        colors = [rgb(finger_color(i)) for i in range(len(fingers))]
    round_tips = bool(ht.plate_round.size) and bool(np.all(ht.plate_round))
    _log_boxes(rr, rec, f"{root}/plates", *plates, colors, fill, labels, spheres=round_tips)
    rec.log(
        f"{root}/skeleton",
        rr.LineStrips3D(
            list(ht.skeleton[k]),
            radii=0.001 if ghost else 0.002,
            colors=[ghost or [50, 50, 50]],
        ),
    )


def _log_boxes(rr, rec, path: str, half, center, quat, colors, fill, labels=None, spheres=False):
    """``path``: boxes of half sizes ``half (B, 3)`` at ``center (B, 3)``, turned by ``quat
    (B, 4)`` (x, y, z, w); with ``spheres``, the ellipsoids inscribed in them (round tips)."""
    kind = rr.Ellipsoids3D if spheres else rr.Boxes3D
    rec.log(
        path,
        kind(
            half_sizes=half,
            centers=center,
            quaternions=[rr.Quaternion(xyzw=v) for v in quat],
            colors=colors,
            fill_mode=fill,
            labels=labels,
        ),
    )
