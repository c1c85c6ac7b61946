"""Plan files (``.npz``, docs/design.md "Plan files"): write atomically, read with validation
into a :class:`~jaxmanip.io.plan.Plan` (host-side).

K samples along the path (edges concatenated, each edge's samples including both its ends), E
edges, F fingers, J joints; {U} components, SI units, float64:

  t (K,) [s]            time from the start          edge (K,) int    the edge of each sample
  object_pos (K, 3)     object mass centre           object_rot (K, 3, 3)  object rotation
  q, qd, tau (K, J)     joints, their rates, the actuator torques of eq. 11
  contact_point, contact_normal, contact_force (K, F, 3)  contacts (normal into the object),
                        the force each finger exerts on the object (eqs. 6, 7)
  mode (E, F) int       each edge's contact mode (0 rolling, 1 sliding; OPTIMAL_CM's choice;
                        2 lifted: a regrasp edge, one finger off the object: docs/design.md,
                        "Lifted fingers")
  nodes_pos (E + 1, 3), nodes_rot (E + 1, 3, 3)  the subgoals X_0 ... X_E of the path
  meta                  a JSON string: config, model (URDF text), seed, counts, solver, tree
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PlanFileError
from ..planning.path import SAMPLE_FIELDS
from .plan import FORMAT_VERSION, KEYS, SAMPLE_KEYS, Plan

if TYPE_CHECKING:
    from ..config import Config
    from ..kernels.hand import HandModel

__all__ = [
    "KEYS",
    "SAMPLE_KEYS",
    "Plan",
    "as_plan",
    "plan_arrays",
    "plan_model",
    "read_plan",
    "write_plan",
]


def plan_arrays(result, cfg, model) -> dict:
    """The plan file's arrays (module docstring: names and shapes) and ``meta`` (a JSON
    string) for a successful :class:`~jaxmanip.planning.tree.PlanResult` made with ``cfg`` and
    ``model``; ValueError for an unsuccessful one. Host-side."""
    from .. import __version__
    from ..planning.params import solver_settings

    if not result.success:
        raise ValueError("plan_arrays needs a successful plan")
    out = path_arrays(result.path)
    nodes = result.path_nodes
    # the path's nodes: the subgoals, then X_goal (or, inside planner.goal_tolerance, the
    # subgoal that ended the search, the last of path_nodes already)
    end = [] if result.goal_node is not None else [0]
    out["nodes_pos"] = np.concatenate([result.nodes_pos[nodes], result.goal_pos[None][end]])
    out["nodes_rot"] = np.concatenate([result.nodes_rot[nodes], result.goal_rot[None][end]])
    s = solver_settings(cfg)
    meta = {
        "config": cfg.to_dict(),
        "model": model_meta(cfg, model),
        "seed": result.seed,
        **{k: v for k, v in result.counts().items() if k != "seed"},
        "solver": {
            "outer_iterations": s.outer_iterations,
            "inner_iterations": s.inner_iterations,
            "eps": float(s.eps),
            "rho": float(s.rho),
            "res_tol": float(s.res_tol),
            "step_tol": float(s.step_tol),
            "slip_tol": float(s.slip_tol),
            "f_min": float(s.f_min),
            "f_max": float(s.f_max),
            "gap_tol": cfg.contact.gap_tol,
            "rank_tol": cfg.contact.rank_tol,
        },
        "tree": tree_meta(result),
        "version": __version__,
        "format": FORMAT_VERSION,
    }
    out["meta"] = np.array(json.dumps(meta))
    return out


def path_arrays(path: list) -> dict:
    """The per-sample arrays (:data:`SAMPLE_KEYS`) and ``mode`` (E, F) of a path: its edges
    (:class:`~jaxmanip.planning.path.PathEdge`, as :attr:`tree.PlanResult.path` and refinement hold
    them) in order, each edge's times offset by the durations before it."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in SAMPLE_KEYS}
    t0 = 0.0
    for e, edge in enumerate(path):
        cols["t"].append(t0 + edge.t)
        t0 += float(edge.t[-1])
        cols["edge"].append(np.full(edge.t.shape[0], e, dtype=np.int64))
        for k in SAMPLE_FIELDS[1:]:
            cols[k].append(np.asarray(getattr(edge, k), dtype=np.float64))
    out = {k: np.concatenate(v) for k, v in cols.items()}
    out["mode"] = np.stack([np.asarray(e.mode, dtype=np.int64) for e in path])
    return out


def model_meta(cfg, model) -> dict:
    """``meta.model``: what a plan was made against (the hand's URDF path and text, the
    object's radii and mass, friction, gravity), so that it can be checked and replayed
    anywhere."""
    return {
        "urdf": model.urdf_path,
        "urdf_xml": Path(model.urdf_path).read_text(),
        "object_radii": list(cfg.object.radii),
        "object_mass": cfg.object.mass,
        "friction": cfg.contact.friction,
        "gravity": list(cfg.world.gravity),
    } | ({"object_exponent": cfg.object.exponent} if cfg.object.exponent != 2.0 else {})


def tree_meta(result) -> dict:
    """The explored tree as JSON-ready lists (for the figures of Figs. 8 and 9): nodes (palm-frame
    positions, w-x-y-z quaternions, parent, mode of the edge into each node), and the edges
    tried by kind (:class:`~jaxmanip.planning.search_tree.EdgeKind`: the candidates drawn, the
    partial extensions, the re-centrings, each with the node it was tried from and the per-mode
    reason names; the regrasps)."""
    from ..kernels.contact import mode_name
    from ..kernels.geometry import quat_wxyz_from_matrix
    from ..planning.local_planner import reason_name
    from ..planning.search_tree import EdgeKind

    quat = lambda R: [float(v) for v in np.asarray(quat_wxyz_from_matrix(np.asarray(R)))]  # noqa: E731

    def entries(log) -> list[dict]:
        return [
            {
                "pos": np.asarray(c.pos).tolist(),
                "quat": quat(c.rot),
                "near": int(c.near),
                "reachable": bool(c.reachable),
                "reasons": [reason_name(r) for r in c.reason],
                "first_fail": [int(v) for v in c.first_fail],
                "to_goal": c.kind is EdgeKind.GOAL,
            }
            for c in log
        ]

    # the modes node_mode indexes: the admissible ones, then a regrasp mode per finger
    all_modes = result.all_modes
    return {
        "nodes_pos": np.asarray(result.nodes_pos).tolist(),
        "nodes_quat": [quat(R) for R in result.nodes_rot],
        "parent": [int(p) for p in result.parent],
        "node_mode": [mode_name(all_modes[m]) if m >= 0 else None for m in result.node_mode],
        "path_nodes": [int(k) for k in result.path_nodes],
        "modes": [mode_name(m) for m in result.modes],
        # the candidates drawn (X_rand; kind GOAL: a goal-biased one that went to X_goal)
        "candidates": entries(result.drawn),
        # the feasible prefixes of failed edges tried as edges (planner.partial_extension)
        "partial_edges": entries(result.tried(EdgeKind.PARTIAL)),
        # the edges that re-centred sliding contacts in place (planner.recentre_margin)
        "recentre_edges": entries(result.tried(EdgeKind.RECENTRE)),
        # the regrasps tried (planner.gaiting): node, whether one was made, the finger moved
        # and the node it made, per lifted finger whether the others hold the object and the
        # reasons its candidates failed
        "regrasps": [
            {
                "near": int(r.near),
                "reachable": bool(r.reachable),
                "finger": int(r.finger),
                "node": int(r.node),
                "holds": [bool(h) for h in r.holds],
                "reasons": r.reasons,
            }
            for r in result.tried(EdgeKind.REGRASP)
        ],
    }


def write_plan(path: str | Path, arrays: dict) -> None:
    """Write a plan file (the dict :func:`plan_arrays` makes) atomically (host-side): an existing
    file is never left half-written; :class:`PlanFileError` when it cannot be written."""
    from .files import atomic_open

    with atomic_open(path, "wb", error=PlanFileError) as f:
        np.savez(f, **arrays)


def as_plan(plan: Plan | str | os.PathLike | dict) -> Plan:
    """A :class:`~jaxmanip.io.plan.Plan` from a plan (returned as it is), a plan file's path
    (:func:`read_plan`), or a dict of a file's arrays (``meta`` a mapping or the JSON string
    :func:`plan_arrays` makes), validated as :func:`read_plan` validates a file
    (:meth:`Plan.from_arrays <jaxmanip.io.plan.Plan.from_arrays>`); PlanFileError otherwise."""
    if isinstance(plan, Plan):
        return plan
    if isinstance(plan, (str, os.PathLike)):
        return read_plan(plan)
    if not isinstance(plan, dict):
        raise PlanFileError(
            f"expected a plan, a plan file path or a plan dict, got {type(plan).__name__}"
        )
    return Plan.from_arrays(plan)


def plan_model(plan: Plan) -> tuple[Config, HandModel]:
    """(config, hand model) a read plan was made with, from its meta alone (``plan.meta``).

    The hand is the file ``meta.model.urdf`` when it still holds the text the plan recorded,
    else ``meta.model.urdf_xml`` parsed through a temporary file that is removed again (the
    model's ``urdf_path`` then names that removed file).

    Host-side (numpy and Python; not traceable).
    """
    from ..config import PAPER_SEARCH, parse_config
    from ..kernels.hand import hand_settings, load_hand

    data = {**plan.meta.config}
    # a search key the plan's version did not have: the paper's value, which that version used
    planner = dict(data.get("planner", {}))
    for key, value in PAPER_SEARCH.items():
        planner.setdefault(key.split(".")[1], value)
    data["planner"] = planner
    cfg = parse_config(data, "<plan meta>", base=Path("."))
    urdf, xml = plan.meta.model.urdf, plan.meta.model.urdf_xml
    if urdf and Path(urdf).is_file() and Path(urdf).read_text() == xml:
        return cfg, hand_settings(cfg, load_hand(urdf))
    with tempfile.TemporaryDirectory(prefix="jaxmanip-plan-") as d:
        p = Path(d) / "hand.urdf"
        p.write_text(xml)
        return cfg, hand_settings(cfg, load_hand(p))


def read_plan(path: str | os.PathLike) -> Plan:
    """Read and validate a plan file (host-side) into a :class:`~jaxmanip.io.plan.Plan`;
    :class:`PlanFileError` on anything malformed (a missing key, a wrong shape, meta that is not
    JSON), naming the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise PlanFileError(f"{path}: plan file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise PlanFileError(
            f"{path}: not a readable .npz plan file ({type(e).__name__}: {e})"
        ) from None
    return Plan.from_arrays(data, str(path))
