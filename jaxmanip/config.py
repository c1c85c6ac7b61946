"""Configuration: a TOML file per task, validated on load (host only).

Every section and key of ``configs/yashima2004.toml`` is required, except the few beyond the paper
whose field says ``default=`` (the search options, whose defaults are the search measured best on
random goals, not the paper's algorithm: docs/design.md, "Beyond the paper"; and
``task.init_position``, which the grasp solve finds when it is left out); unknown keys are errors,
so a typo never silently falls back to a default. Errors are :class:`~jaxmanip.errors.ConfigError`
naming the file and the dotted key. Paths (``hand.urdf``) are relative to the config file.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigError


def _configs_dir() -> Path:
    """configs/: the repository's when run from a checkout, else the copy shipped in the wheel."""
    here = Path(__file__).resolve().parent
    for d in (here.parent / "configs", here / "configs"):
        if (d / "yashima2004.toml").is_file():
            return d
    return here.parent / "configs"


CONFIGS_DIR = _configs_dir()
DEFAULT_CONFIG = CONFIGS_DIR / "yashima2004.toml"


def _field(
    kind: str,
    *,
    n: int | None = None,
    lo: float | None = None,
    lo_open: bool = False,
    hi: float | None = None,
    choices: tuple = (),
    default: Any = dataclasses.MISSING,
    doc: str = "",
) -> Any:
    meta: dict[str, Any] = {
        "kind": kind,
        "n": n,
        "lo": lo,
        "lo_open": lo_open,
        "hi": hi,
        "doc": doc,
    }
    meta.update(choices=choices, optional=default is not dataclasses.MISSING)
    return dataclasses.field(default=default, metadata=meta)


def _pos(kind="float", **kw):
    return _field(kind, lo=0.0, lo_open=True, **kw)


def _nonneg(kind="float", **kw):
    return _field(kind, lo=0.0, **kw)


@dataclasses.dataclass(frozen=True, kw_only=True)
class HandSection:
    urdf: str = _field("path")
    # plan every torque within (1 - effort_margin) of its URDF effort: headroom for the feedback
    # that corrects model error when the plan runs (jaxmanip replay)
    effort_margin: float = _field("float", lo=0.0, hi=0.9, default=0.0)
    # the torque limit every joint plans with [N m], in place of the URDF's efforts (a real
    # hand's, where its URDF states far more); left out: the URDF's
    effort: float | None = _pos(default=None)
    # round fingertips (a collision <sphere>): the usable cap's centre direction in the leaf
    # link's frame and its half-angle; left out: the sphere's collision frame +z and 90 deg
    tip_axis: tuple | None = _field("floats", n=3, default=None)
    tip_cap_deg: float | None = _field("float", lo=0.0, lo_open=True, hi=90.0, default=None)


@dataclasses.dataclass(frozen=True, kw_only=True)
class ObjectSection:
    radii: tuple = _pos("floats", n=3)
    mass: float = _pos()
    exponent: float = _field("float", lo=2.0, hi=10.0, default=2.0)  # 2: the ellipsoid


@dataclasses.dataclass(frozen=True, kw_only=True)
class ContactSection:
    friction: float = _pos()
    f_min: float = _pos()
    f_max: float = _pos()
    slip_tol: float = _pos()
    gap_tol: float = _pos()
    plate_margin: float = _nonneg()
    clearance: float = _nonneg()
    rank_tol: float = _pos()
    # Rolling contacts are planned inside the cone mu (1 - friction_margin), sliding ones with mu
    # (kinetic friction is the physics', not a choice): a margin against model error.
    friction_margin: float = _field("float", lo=0.0, hi=0.9, default=0.0)


@dataclasses.dataclass(frozen=True, kw_only=True)
class WorldSection:
    gravity: tuple = _field("floats", n=3)


@dataclasses.dataclass(frozen=True, kw_only=True)
class TaskSection:
    # None (key left out): the object rests where the grasp solve puts it (grasp.resolve_task)
    init_position: tuple | None = _field("floats", n=3, default=None)
    init_quaternion: tuple = _field("floats", n=4)
    goal_axis: tuple = _field("floats", n=3)
    goal_angle_deg: float = _field("float", lo=-360.0, hi=360.0)
    goal_translation: tuple = _field("floats", n=3)


@dataclasses.dataclass(frozen=True, kw_only=True)
class GraspSection:
    azimuth_deg: tuple = _field("floats")
    elevation_deg: tuple = _field("floats", lo=-90.0, hi=90.0)
    q_guess_deg: tuple = _field("floats")


@dataclasses.dataclass(frozen=True, kw_only=True)
class TrajectorySection:
    dT: float = _pos()
    random_dT: bool = _field("bool")
    dT_range: tuple = _pos("floats", n=2)
    steps: int = _field("int", lo=21)


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlannerSection:
    w_r: float = _field("float", lo=1.0)
    w_p: float = _nonneg()
    w_phi: float = _nonneg()
    angle_range_deg: float = _field("float", lo=0.0, hi=180.0)
    max_iterations: int = _field("int", lo=0)
    capacity: int = _field("int", lo=2)
    recentre_gain: float = _nonneg()
    # which search (docs/search.md): "path" plans the object's path first (waypoints along the
    # init -> goal geodesic), then the contacts and regrasps along it; "tree" is the paper's
    # EXTEND_RANDOM_TREE with the options below at their defaults or as named; "paper" is the
    # tree as the paper states it (every option below it leaves out at the paper's value)
    search: str = _field("choice", choices=("path", "tree", "paper"), default="path")
    # the object-path search: waypoints this many degrees apart along the geodesic (at least
    # one: X_goal), the frontier's edges per batched REACHABLE call, and its width (states
    # extended per call)
    path_step_deg: float = _field("float", lo=1.0, hi=180.0, default=15.0)
    path_batch: int = _field("int", lo=1, default=16)
    path_beam: int = _field("int", lo=1, default=4)
    # when the object-path search stops without a plan (its frontier died, or it tried
    # max_iterations edges), the tree goes on growing from its nodes with max_iterations
    # candidates of its own (docs/search.md, "The tree after the path"); false: it stops there
    path_fallback: bool = _field("bool", default=True)
    # the search beyond the paper (SEARCH_KEYS): a config that leaves one out gets the best
    # search measured on random goals (bench/bench_goals.py: partial_extension 0.3 and 5 slip
    # targets, the rest the paper's); search = "paper" (or --search paper) the paper's values
    steer_step: float = _nonneg(default=0.0)  # extend toward X_rand by at most this rho; 0: off
    goal_bias: float = _field("float", lo=0.0, hi=1.0, default=0.0)  # P(X_rand = X_goal)
    sampling: str = _field("choice", choices=("paper", "geodesic"), default="paper")
    # try X_new -> X_goal only from subgoals within this rho of the goal; 0: from every one
    connect_radius: float = _nonneg(default=0.0)
    # stop once the tree's node nearest to X_goal (by rho) has not improved over this many
    # candidates (stop reason "stalled"); 0: never
    stall_candidates: int = _field("int", lo=0, default=0)
    # [mm, deg]: a subgoal this close to X_goal (both) ends the search there; 0, 0: X_goal exactly
    goal_tolerance: tuple = _nonneg("floats", n=2, default=(0.0, 0.0))
    # K targets a sliding finger's re-centring may move its contact toward, each (mode, target)
    # one more instance of REACHABLE's batch (OPTIMAL_CM keeps the cheapest feasible): the plate
    # centre, and K - 1 points on a circle of slip_target_radius (fraction of the plate's half
    # size less contact.plate_margin) around it; 1: the centre alone (the paper's re-centring)
    slip_targets: int = _field("int", lo=1, default=5)
    slip_target_radius: float = _field("float", lo=0.0, hi=1.0, default=0.5)
    # partial extension: an edge that fails (every mode) after at least this fraction of its
    # samples leaves its feasible prefix as a candidate subgoal (the pose at its last passing
    # sample, reached at rest in the same dT), checked in the next batched call; 0: off (1:
    # never either: the last passing sample of a failed edge is short of its end)
    partial_extension: float = _field("float", lo=0.0, hi=1.0, default=0.3)
    # node selection by the hand state: X_near minimises rho + margin_weight (1 - m), m in [0, 1]
    # the node's least margin (joints to their limits, contacts to their plate's edges,
    # normalised: 1 at mid-range and at the plate centre); 0: rho alone (paper)
    margin_weight: float = _nonneg(default=0.0)
    # re-centring in place: a new subgoal whose plate margin (node_margins: 1 at the plate
    # centre, 0 at an edge) is below this is followed by the edge from it to its own pose, the
    # object at rest and only modes with a sliding finger allowed (each sliding contact moves
    # toward its plate's centre or a slip target); when feasible, the hand state reached is a
    # new subgoal at the same pose; 0: off (paper)
    recentre_margin: float = _field("float", lo=0.0, hi=1.0, default=0.0)
    # finger gaiting (jaxmanip.planning.regrasp): a new subgoal whose least margin (node_margins' joint
    # and plate margins) is below regrasp_margin is followed by a regrasp edge, one finger
    # lifted, moved through free space and put down elsewhere while the others hold the object
    # still (needs a hand of four fingers or more); a hand capability, not a search key
    gaiting: bool = _field("bool", default=False)
    regrasp_margin: float = _field("float", lo=0.0, hi=1.0, default=0.3)


@dataclasses.dataclass(frozen=True, kw_only=True)
class SolverSection:
    outer_iterations: int = _field("int", lo=1)
    inner_iterations: int = _field("int", lo=1)
    eps: float = _pos()
    rho: float = _pos()
    relaxation: float = _field("float", lo=0.0, lo_open=True, hi=2.0)
    tol_residual: float = _pos()
    tol_step: float = _pos()
    early_exit: bool = _field("bool")


@dataclasses.dataclass(frozen=True, kw_only=True)
class CostSection:
    torque_weights: tuple = _nonneg("floats")


@dataclasses.dataclass(frozen=True, kw_only=True)
class ReplaySection:
    """``jaxmanip replay`` (jaxmanip/sim): the MuJoCo model, the tracking controller, tolerances
    and the ranges ``--robustness`` draws perturbations from. Every key may be left out."""

    timestep: float = _pos(default=0.0005)  # [s]
    kp: float = _pos(default=200.0)  # joint stiffness [N m/rad]; kd = 2 sqrt(kp M_ii)
    impratio: float = _field("float", lo=1.0, default=10.0)
    solver_tolerance: float = _pos(default=1e-10)
    solver_iterations: int = _field("int", lo=1, default=200)
    ccd_tolerance: float = _pos(default=1e-10)  # MuJoCo's default 1e-6 tilts contact normals
    solref_timeconst: float = _pos(default=0.002)  # [s], >= 2 timesteps
    solimp_dmin: float = _field("float", lo=0.0, hi=1.0, default=0.99)
    solimp_dmax: float = _field("float", lo=0.0, hi=1.0, default=0.999)
    solimp_width: float = _pos(default=0.001)  # [m]
    slip_regularisation: float = _pos(default=0.002)  # v_eps of sliding friction [m/s]
    # "object": the motors also carry a grasp impedance on the object's pose (jaxmanip/sim/
    # feedback.py; docs/replay.md, "Object feedback"), critically damped at this bandwidth;
    # "none": open loop (the joint servos alone), what the tolerances judge a plan by
    feedback: str = _field("choice", choices=("none", "object"), default="none")
    object_bandwidth: float = _pos(default=20.0)  # [rad/s]
    drop_distance: float = _pos(default=0.02)  # object this far from the plan: dropped [m]
    # within tolerance (nominal replay, and each --perturb replay)
    pos_tol: float = _pos(default=0.001)  # final object position error [m]
    rot_tol_deg: float = _pos(default=0.5)  # final object orientation error [deg]
    force_tol: float = _pos(default=0.02)  # median relative normal-force error (net wrench)
    # ... no planned contact lost in more than this fraction of its steps
    contact_lost_tol: float = _field("float", lo=0.0, hi=1.0, default=0.1)
    effort_tol: float = _pos(default=1.0)  # max requested torque / URDF effort
    # --robustness: factors (friction, mass, radii) and magnitudes drawn uniformly in [lo, hi]
    robust_pos_tol: float = _pos(default=0.003)  # [m]
    robust_rot_tol_deg: float = _pos(default=1.5)  # [deg]
    robust_fraction: float = _field("float", lo=0.0, hi=1.0, default=0.95)  # exit 0 at or above
    robust_friction: tuple = _pos("floats", n=2, default=(0.8, 1.0))
    robust_mass: tuple = _pos("floats", n=2, default=(1.0, 1.1))
    robust_radii: tuple = _pos("floats", n=2, default=(1.0, 1.0))
    robust_torque_noise: tuple = _nonneg("floats", n=2, default=(0.0, 0.05))
    robust_pose: tuple = _nonneg("floats", n=2, default=(0.0, 0.0))  # [m]


@dataclasses.dataclass(frozen=True, kw_only=True)
class TasksSection:
    """``jaxmanip sweep --tasks random:N[:SEED]``: the ranges random goals are drawn from (axis
    uniform on the sphere; jaxmanip.study.tasks.random_goals). Every key may be left out."""

    angle_deg: tuple = _field("floats", n=2, lo=0.0, hi=180.0, default=(10.0, 60.0))
    translation: float = _nonneg(default=0.03)  # each component uniform in [-this, this] [m]


@dataclasses.dataclass(frozen=True, kw_only=True)
class Config:
    """A validated task configuration. ``path`` is the file it came from (absolute)."""

    hand: HandSection
    object: ObjectSection
    contact: ContactSection
    world: WorldSection
    task: TaskSection
    grasp: GraspSection
    trajectory: TrajectorySection
    planner: PlannerSection
    solver: SolverSection
    cost: CostSection
    replay: ReplaySection = dataclasses.field(default_factory=ReplaySection)
    tasks: TasksSection = dataclasses.field(default_factory=TasksSection)
    path: str = ""

    def to_dict(self) -> dict:
        """The resolved configuration as plain mappings (for plan-file ``meta``)."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "path":
                continue
            sec = getattr(self, f.name)
            out[f.name] = {
                k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(sec).items()
                if v is not None  # an optional key left out (TOML has no null)
            }
        return out

    @property
    def urdf_path(self) -> Path:
        return Path(self.hand.urdf)


# The keys that decide the compiled programs' shapes: configs differing in one need another
# planner (Planner.set_task refuses them; a study starts a planner per value).
SHAPE_KEYS = (
    "trajectory.steps",
    "planner.capacity",
    "planner.slip_targets",
    "hand.urdf",
    "object.exponent",
    "planner.gaiting",
    "planner.search",
    "planner.path_batch",
)

# The search beyond the paper: [planner] keys a config may leave out (then their defaults,
# PlannerSection's, are used); the shipped configs leave them all out.
SEARCH_KEYS = tuple(
    f"planner.{f.name}"
    for f in dataclasses.fields(PlannerSection)
    if f.default is not dataclasses.MISSING
    and f.name not in ("goal_tolerance", "gaiting", "regrasp_margin")
)

# The paper's algorithm in those keys (planner.search = "paper", --search paper; a plan file written
# before a key existed was made with its value here).
PAPER_SEARCH: dict[str, Any] = {
    "planner.search": "paper",
    "planner.steer_step": 0.0,
    "planner.goal_bias": 0.0,
    "planner.sampling": "paper",
    "planner.connect_radius": 0.0,
    "planner.stall_candidates": 0,
    "planner.slip_targets": 1,
    "planner.slip_target_radius": 0.5,
    "planner.partial_extension": 0.0,
    "planner.margin_weight": 0.0,
    "planner.recentre_margin": 0.0,
    # the object-path search's keys, which the paper's tree does not read: their defaults
    "planner.path_step_deg": 15.0,
    "planner.path_batch": 16,
    "planner.path_beam": 4,
    "planner.path_fallback": True,
}


def search_defaults() -> dict[str, Any]:
    """Every search key (:data:`SEARCH_KEYS`) and its default: what a config that leaves them
    out gets (``jaxmanip plan --search defaults`` and ``sweep --search defaults`` apply it over
    a config that names them)."""
    fields = {f.name: f.default for f in dataclasses.fields(PlannerSection)}
    return {k: fields[k.split(".")[1]] for k in SEARCH_KEYS}


def search_overrides(search: str) -> dict[str, Any]:
    """The overrides of ``--search`` (``jaxmanip plan``, ``sweep``): "config" none; "paper"
    :data:`PAPER_SEARCH` (the paper's tree, every option at the paper's value); "tree" or
    "path" that search with the config's options; "defaults" :func:`search_defaults`."""
    if search == "config":
        return {}
    if search == "paper":
        return dict(PAPER_SEARCH)
    if search == "defaults":
        return search_defaults()
    return {"planner.search": search}


def with_overrides(cfg: Config, overrides: dict) -> Config:
    """``cfg`` with ``{"section.key": value}`` replaced, validated as the config loader
    validates a file (ConfigError names the bad key)."""
    data = cfg.to_dict()
    for key, value in overrides.items():
        sec, _, name = key.partition(".")
        if sec not in data or not name:
            raise ConfigError(cfg.path, key, "unknown key (expected SECTION.KEY)")
        data[sec][name] = list(value) if isinstance(value, tuple) else value
    return dataclasses.replace(
        parse_config(data, cfg.path, base=Path(cfg.path).parent), path=cfg.path
    )


def with_search(cfg: Config, search: str) -> Config:
    """``cfg`` with the search of ``--search`` (:func:`search_overrides`), validated."""
    overrides = search_overrides(search)
    return with_overrides(cfg, overrides) if overrides else cfg


def config_value(cfg: Config, key: str) -> Any:
    """The value of a dotted ``section.key`` of a config (host-side)."""
    section, name = key.split(".")
    return getattr(getattr(cfg, section), name)


def shape_key(cfg: Config) -> tuple:
    """The values of :data:`SHAPE_KEYS` in ``cfg``: equal for configs one compiled planner serves."""
    return tuple(config_value(cfg, k) for k in SHAPE_KEYS)


_SECTIONS = {f.name: f.type for f in dataclasses.fields(Config) if f.name != "path"}
_SECTION_TYPES = {
    "hand": HandSection,
    "object": ObjectSection,
    "contact": ContactSection,
    "world": WorldSection,
    "task": TaskSection,
    "grasp": GraspSection,
    "trajectory": TrajectorySection,
    "planner": PlannerSection,
    "solver": SolverSection,
    "cost": CostSection,
    "replay": ReplaySection,
    "tasks": TasksSection,
}
# sections that may be left out (every key has a default)
_OPTIONAL_SECTIONS = ("replay", "tasks")


def _check_number(file, key, v, meta, want_int=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(
            file,
            key,
            f"expected {'an integer' if want_int else 'a number'}, got {type(v).__name__} {v!r}",
        )
    if want_int and not isinstance(v, int):
        raise ConfigError(file, key, f"expected an integer, got {v!r}")
    if not math.isfinite(v):
        raise ConfigError(file, key, f"must be finite, got {v!r}")
    lo, hi = meta["lo"], meta["hi"]
    if lo is not None and (v <= lo if meta["lo_open"] else v < lo):
        raise ConfigError(
            file, key, f"must be {'>' if meta['lo_open'] else '>='} {lo:g}, got {v!r}"
        )
    if hi is not None and v > hi:
        raise ConfigError(file, key, f"must be <= {hi:g}, got {v!r}")
    return int(v) if want_int else float(v)


def _convert(file: str, key: str, v: Any, meta: Mapping[str, Any], base: Path) -> Any:
    kind = meta["kind"]
    if kind == "float":
        return _check_number(file, key, v, meta)
    if kind == "int":
        return _check_number(file, key, v, meta, want_int=True)
    if kind == "bool":
        if not isinstance(v, bool):
            raise ConfigError(file, key, f"expected true or false, got {v!r}")
        return v
    if kind == "path":
        if not isinstance(v, str) or not v:
            raise ConfigError(file, key, f"expected a file path string, got {v!r}")
        p = Path(v)
        return str((p if p.is_absolute() else base / p).resolve())
    if kind == "floats":
        if not isinstance(v, list):
            raise ConfigError(
                file, key, f"expected a list of numbers, got {type(v).__name__} {v!r}"
            )
        if meta["n"] is not None and len(v) != meta["n"]:
            raise ConfigError(file, key, f"expected {meta['n']} numbers, got {len(v)}")
        return tuple(_check_number(file, f"{key}[{i}]", x, meta) for i, x in enumerate(v))
    if kind == "choice":
        if v not in meta["choices"]:
            raise ConfigError(
                file, key, f"expected one of {', '.join(map(repr, meta['choices']))}, got {v!r}"
            )
        return v
    raise AssertionError(kind)


def parse_config(data: dict, file: str = "<config>", base: Path | None = None) -> Config:
    """Validate a mapping (as read from TOML) into a :class:`Config`."""
    base = Path(file).resolve().parent if base is None else base
    if not isinstance(data, dict):
        raise ConfigError(file, "", "top level must be a table")
    for name in data:
        if name not in _SECTION_TYPES:
            raise ConfigError(
                file, name, f"unknown section (expected one of {', '.join(_SECTION_TYPES)})"
            )
    sections = {}
    for name, cls in _SECTION_TYPES.items():
        if name not in data and name not in _OPTIONAL_SECTIONS:
            raise ConfigError(file, name, "missing section")
        table = data.get(name, {})
        if not isinstance(table, dict):
            raise ConfigError(file, name, "must be a table")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for k in table:
            if k not in fields:
                raise ConfigError(
                    file, f"{name}.{k}", f"unknown key (expected one of {', '.join(fields)})"
                )
        vals = {}
        if name == "planner" and table.get("search") == "paper":  # the paper's option values
            vals = {k.split(".")[1]: v for k, v in PAPER_SEARCH.items()}
        for k, f in fields.items():
            if k not in table:
                if f.metadata["optional"]:
                    continue  # the field's default (the paper's value under search = "paper")
                raise ConfigError(file, f"{name}.{k}", "missing key")
            vals[k] = _convert(file, f"{name}.{k}", table[k], f.metadata, base)
        sections[name] = cls(**vals)
    cfg = Config(**sections, path=str(Path(file).resolve()) if not file.startswith("<") else file)
    _cross_checks(cfg, file)
    return cfg


def _cross_checks(cfg: Config, file: str) -> None:
    t = cfg.task
    if math.sqrt(sum(x * x for x in t.goal_axis)) < 1e-9:
        raise ConfigError(file, "task.goal_axis", "must be a non-zero vector")
    if math.sqrt(sum(x * x for x in t.init_quaternion)) < 1e-9:
        raise ConfigError(file, "task.init_quaternion", "must be a non-zero quaternion")
    c = cfg.contact
    if c.f_max <= c.f_min:
        raise ConfigError(
            file, "contact.f_max", f"must be > contact.f_min = {c.f_min:g}, got {c.f_max:g}"
        )
    lo, hi = cfg.trajectory.dT_range
    if hi < lo:
        raise ConfigError(file, "trajectory.dT_range", f"lower bound {lo:g} exceeds upper {hi:g}")
    for f in dataclasses.fields(ReplaySection):
        v = getattr(cfg.replay, f.name)
        if f.name.startswith("robust_") and isinstance(v, tuple) and v[1] < v[0]:
            raise ConfigError(
                file, f"replay.{f.name}", f"lower bound {v[0]:g} exceeds upper {v[1]:g}"
            )
    lo, hi = cfg.tasks.angle_deg
    if hi < lo:
        raise ConfigError(file, "tasks.angle_deg", f"lower bound {lo:g} exceeds upper {hi:g}")
    if cfg.replay.solref_timeconst < 2 * cfg.replay.timestep:
        raise ConfigError(
            file,
            "replay.solref_timeconst",
            f"must be >= 2 replay.timestep = {2 * cfg.replay.timestep:g} (MuJoCo's stability "
            f"rule), got {cfg.replay.solref_timeconst:g}",
        )
    g = cfg.grasp
    if len(g.azimuth_deg) != len(g.elevation_deg):
        raise ConfigError(
            file,
            "grasp.elevation_deg",
            f"needs one angle per finger ({len(g.azimuth_deg)}), got {len(g.elevation_deg)}",
        )


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a TOML config (default: the paper's task).

    Host-side (numpy and Python; not traceable).
    """
    path = Path(path) if path is not None else DEFAULT_CONFIG
    file = str(path)
    if not path.is_file():
        raise ConfigError(file, "", "config file not found")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(file, "", f"malformed TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(file, "", f"cannot read: {e}") from None
    return parse_config(data, file)


def check_against_model(cfg: Config, model) -> None:
    """Checks that need the hand: per-finger and per-joint list lengths."""
    file = cfg.path
    F, J = model.n_fingers, model.n_joints
    for key, vals, n in (
        ("grasp.azimuth_deg", cfg.grasp.azimuth_deg, F),
        ("grasp.elevation_deg", cfg.grasp.elevation_deg, F),
        ("grasp.q_guess_deg", cfg.grasp.q_guess_deg, J),
        ("cost.torque_weights", cfg.cost.torque_weights, J),
    ):
        if len(vals) != n:
            raise ConfigError(
                file,
                key,
                f"needs {n} values for this hand ({F} fingers, {J} joints), got {len(vals)}",
            )
    if cfg.object.exponent != 2.0 and not all(model.round_tips):
        why = "an exponent above 2 needs round fingertips (a plate's contact is not unique)"
        raise ConfigError(file, "object.exponent", why)


def load_model(cfg: Config):
    """The hand of a config, loaded and cross-checked (ConfigError names the key on failure).

    Host-side (numpy and Python; not traceable).
    """
    from .kernels.hand import hand_settings, load_hand

    try:
        model = load_hand(cfg.hand.urdf)
    except ConfigError as e:
        raise ConfigError(cfg.path, "hand.urdf", str(e)) from None
    model = hand_settings(cfg, model)
    check_against_model(cfg, model)
    return model
