"""The plan: the project's central artefact, as a typed value (docs/design.md, "Plan files").

A :class:`Plan` is what :func:`~jaxmanip.io.planfile.read_plan` returns and every consumer
(check, replay, views, refinement, studies) reads by attribute:

  plan.samples   :class:`Samples`, K samples along the path (edges concatenated, both ends of
                 each edge included, so a node between two edges appears twice)
  plan.edges     :class:`Edges`, E edges: each one's contact mode (E, F) and its samples
  plan.nodes     :class:`Nodes`, the E + 1 subgoals X_0 ... X_E of the path
  plan.meta      :class:`PlanMeta`, what the plan was made with (config, model, seed, counts,
                 solver, the explored tree)

Palm-frame components, SI units, float64. :meth:`Plan.to_arrays` gives the file's arrays (the
format of docs/design.md, unchanged since format 1); :meth:`Plan.from_arrays` validates them.

Host-side (numpy and Python; not traceable).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ..errors import PlanFileError
from ..planning.path import SAMPLE_FIELDS

FORMAT_VERSION = 1

# the per-sample arrays, in the file's order: an edge's sample fields (planning.path, which
# cannot import the file format) with the edge index after t
SAMPLE_KEYS = (SAMPLE_FIELDS[0], "edge", *SAMPLE_FIELDS[1:])
KEYS = SAMPLE_KEYS + ("mode", "nodes_pos", "nodes_rot", "meta")
# the meta keys every plan file has (format 1)
REQUIRED_META = ("config", "model", "seed", "mode_sequence", "switches", "edges", "solver")


@dataclasses.dataclass(frozen=True)
class Samples:
    """K samples of a path, F fingers, J joints.

    t (K,) [s] time from the start of the plan; edge (K,) int the edge of each sample;
    object_pos (K, 3) the object's mass centre; object_rot (K, 3, 3) object -> palm;
    q, qd, tau (K, J) joints, their rates and the actuator torques of eq. 11;
    contact_point, contact_normal, contact_force (K, F, 3): the contact on the object's
    surface, its normal (into the object) and the force each finger exerts on the object
    (eqs. 6, 7); a lifted finger's force is zero and its point NaN inside a regrasp edge.
    """

    t: np.ndarray
    edge: np.ndarray
    object_pos: np.ndarray
    object_rot: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    contact_point: np.ndarray
    contact_normal: np.ndarray
    contact_force: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def take(self, idx) -> Samples:
        """The samples at ``idx`` (an index array, a slice or a boolean mask over K)."""
        return Samples(**{k: getattr(self, k)[idx] for k in SAMPLE_KEYS})


@dataclasses.dataclass(frozen=True)
class Nodes:
    """The path's E + 1 subgoals: pos (E + 1, 3), rot (E + 1, 3, 3) (object -> palm)."""

    pos: np.ndarray
    rot: np.ndarray

    def __len__(self) -> int:
        return int(self.pos.shape[0])


@dataclasses.dataclass(frozen=True)
class Edges:
    """The path's E edges: mode (E, F) int, each edge's contact mode (0 rolling, 1 sliding,
    2 lifted: a regrasp edge); bounds (E, 2) int, the first and one past the last of its
    samples (its rows of :class:`Samples`, in order)."""

    mode: np.ndarray
    bounds: np.ndarray

    def __len__(self) -> int:
        return int(self.mode.shape[0])

    def samples(self, e: int) -> slice:
        """The rows of :class:`Samples` that edge ``e`` holds."""
        lo, hi = self.bounds[e]
        return slice(int(lo), int(hi))

    @property
    def regrasp(self) -> np.ndarray:
        """(E,) bool: the regrasp edges (one finger lifted)."""
        return np.any(self.mode == 2, axis=-1)


@dataclasses.dataclass(frozen=True)
class ModelMeta:
    """What the plan was made against, enough to check and replay it anywhere: the hand's URDF
    (its path when written and its text), the object's semi-axes, mass and exponent, the
    friction coefficient and gravity (3,)."""

    urdf: str
    urdf_xml: str
    object_radii: tuple[float, ...]
    object_mass: float
    friction: float
    gravity: tuple[float, float, float]
    object_exponent: float = 2.0  # written only when not 2 (an ellipsoid's files as before)

    @classmethod
    def from_dict(cls, m: dict, where: str = "plan") -> ModelMeta:
        """The typed ``meta.model``; PlanFileError naming ``where`` when a key is missing or
        malformed."""
        try:
            gravity = tuple(float(v) for v in m["gravity"])
            if len(gravity) != 3:
                raise ValueError(f"gravity has {len(gravity)} components, not 3")
            return cls(
                urdf=str(m.get("urdf") or ""),
                urdf_xml=str(m["urdf_xml"]),
                object_radii=tuple(float(v) for v in m["object_radii"]),
                object_mass=float(m["object_mass"]),
                friction=float(m["friction"]),
                gravity=gravity,
                object_exponent=float(m.get("object_exponent", 2.0)),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise PlanFileError(
                f"{where}: meta.model is malformed ({type(e).__name__}: {e})"
            ) from None

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if d["object_exponent"] == 2.0:
            del d["object_exponent"]
        return {**d, "object_radii": list(d["object_radii"]), "gravity": list(d["gravity"])}


# the types of the required meta keys other than model (seed: an int or null)
_REQUIRED_TYPES = {
    "config": (dict, "a JSON object"),
    "solver": (dict, "a JSON object"),
    "mode_sequence": (list, "a list of mode names"),
    "switches": (int, "an integer"),
    "edges": (int, "an integer"),
}


@dataclasses.dataclass(frozen=True)
class PlanMeta:
    """The plan's meta: config (the full resolved configuration as a mapping), model
    (:class:`ModelMeta`), seed, Table II's counts (time_s, candidates, subgoals, switches, edges,
    mode_sequence; and success, stop, ratio, iterations, relocations, compile_s as the planner
    reports them), solver (its settings as a mapping), tree (the explored tree, None when not
    recorded: a refined plan's), refine (what a refinement did, None for a planned plan),
    version and format; extra: any other key a file carries, kept for a round trip.

    An optional field that is None is left out of :meth:`to_dict`, unless the file held it as
    null (``nulls``); the file's key order (``order``) is kept, so that a read meta writes back
    the same JSON."""

    config: dict
    model: ModelMeta
    seed: int | None
    switches: int
    edges: int
    mode_sequence: list[str]
    solver: dict
    time_s: float | None = None
    candidates: int | None = None
    subgoals: int | None = None
    ratio: float | None = None
    iterations: int | None = None
    relocations: int | None = None
    success: bool | None = None
    stop: str | None = None
    compile_s: float | None = None
    tree: dict | None = None
    refine: dict | None = None
    version: str | None = None
    format: int = FORMAT_VERSION
    extra: dict = dataclasses.field(default_factory=dict)
    # how the file held its keys: their order, and those it held as null
    order: tuple[str, ...] = dataclasses.field(default=(), repr=False, compare=False)
    nulls: frozenset[str] = dataclasses.field(default=frozenset(), repr=False, compare=False)

    @classmethod
    def from_dict(cls, meta: dict, where: str = "plan") -> PlanMeta:
        """The typed meta of a decoded JSON mapping; PlanFileError naming ``where`` and the key
        for a missing or malformed one."""
        if not isinstance(meta, dict):
            raise PlanFileError(f"{where}: meta must be a JSON object")
        for k in REQUIRED_META:
            if k not in meta:
                raise PlanFileError(f"{where}: meta lacks {k!r}")
        for k, (kind, what) in _REQUIRED_TYPES.items():
            if not isinstance(meta[k], kind):
                raise PlanFileError(
                    f"{where}: meta.{k} must be {what}, got {type(meta[k]).__name__}"
                )
        if meta["seed"] is not None and not isinstance(meta["seed"], int):
            raise PlanFileError(f"{where}: meta.seed must be an integer or null")
        fields = _meta_fields()
        return cls(
            model=ModelMeta.from_dict(meta["model"], where),
            **{k: v for k, v in meta.items() if k in fields and k != "model"},
            extra={k: v for k, v in meta.items() if k not in fields},
            order=tuple(meta),
            nulls=frozenset(k for k, v in meta.items() if v is None),
        )

    def to_dict(self) -> dict:
        """The JSON-ready mapping of the file: the keys in the order read, then the fields set
        since, then extra; None values left out unless the file held them as null (seed is
        always written)."""
        values = {k: getattr(self, k) for k in _meta_fields()}
        values["model"] = self.model.to_dict()
        values.update(self.extra)
        keep = {k for k, v in values.items() if v is not None or k in self.nulls or k == "seed"}
        order = [k for k in self.order if k in keep] + [k for k in values if k not in self.order]
        return {k: values[k] for k in order if k in keep}


def _meta_fields() -> tuple[str, ...]:
    """The meta keys :class:`PlanMeta` holds as fields, in its order (model included, its
    bookkeeping not): a meta made in code writes its keys in this order in every process."""
    return tuple(
        f.name for f in dataclasses.fields(PlanMeta) if f.name not in ("extra", "order", "nulls")
    )


@dataclasses.dataclass(frozen=True)
class Plan:
    """A plan (module docstring): samples (:class:`Samples`, K), edges (:class:`Edges`, E),
    nodes (:class:`Nodes`, E + 1) and meta (:class:`PlanMeta`)."""

    samples: Samples
    edges: Edges
    nodes: Nodes
    meta: PlanMeta

    @property
    def n_fingers(self) -> int:
        return int(self.edges.mode.shape[1])

    @property
    def n_joints(self) -> int:
        return int(self.samples.q.shape[1])

    def edge_samples(self, e: int) -> Samples:
        """The samples of edge ``e`` (times still from the plan's start)."""
        return self.samples.take(self.edges.samples(e))

    def to_arrays(self) -> dict:
        """The file's arrays (``meta`` the JSON string), as :func:`~jaxmanip.io.planfile.write_plan`
        writes them."""
        out = {k: getattr(self.samples, k) for k in SAMPLE_KEYS}
        out.update(mode=self.edges.mode, nodes_pos=self.nodes.pos, nodes_rot=self.nodes.rot)
        out["meta"] = np.array(json.dumps(self.meta.to_dict()))
        return out

    @classmethod
    def from_arrays(cls, data: dict, where: str = "plan") -> Plan:
        """The plan of a file's arrays (``meta`` a JSON string, a 0-d array of one, or a
        mapping), validated: every key present, shapes consistent with each other, samples
        float64, each edge's samples contiguous and in order. PlanFileError naming ``where``
        and the key otherwise."""
        missing = [k for k in KEYS if k not in data]
        if missing:
            raise PlanFileError(f"{where}: not a jaxmanip plan: missing keys {', '.join(missing)}")
        meta = _decode_meta(data["meta"], where)
        arr = {k: np.asarray(data[k]) for k in KEYS if k != "meta"}
        _check_shapes(arr, where)
        edge = arr["edge"].astype(np.int64)
        E = arr["mode"].shape[0]
        bounds = _edge_bounds(edge, E, where)
        samples = Samples(**{k: (edge if k == "edge" else arr[k]) for k in SAMPLE_KEYS})
        return cls(
            samples=samples,
            edges=Edges(mode=arr["mode"].astype(np.int64), bounds=bounds),
            nodes=Nodes(pos=arr["nodes_pos"], rot=arr["nodes_rot"]),
            meta=PlanMeta.from_dict(meta, where),
        )


def _decode_meta(meta, where: str) -> dict:
    """The meta mapping of a JSON string (a 0-d array of one) or of a mapping, whose values
    must then be JSON too; PlanFileError naming ``where`` and the key otherwise."""
    if isinstance(meta, np.ndarray):
        meta = str(meta)
    if isinstance(meta, str):
        try:
            meta = json.loads(meta)
        except ValueError as e:
            raise PlanFileError(f"{where}: meta is not valid JSON: {e}") from None
    elif isinstance(meta, dict):
        for k, v in meta.items():
            try:
                json.dumps(v)
            except (TypeError, ValueError) as e:
                raise PlanFileError(f"{where}: meta.{k} is not JSON: {e}") from None
    if not isinstance(meta, dict):
        raise PlanFileError(f"{where}: meta must be a JSON object")
    return meta


def _check_shapes(a: dict, where: str) -> None:
    K = a["t"].shape[0] if a["t"].ndim == 1 else -1
    if K < 2:
        raise PlanFileError(f"{where}: t must be a 1-D array of at least 2 samples")
    J = a["q"].shape[-1] if a["q"].ndim == 2 else -1
    F = a["contact_point"].shape[1] if a["contact_point"].ndim == 3 else -1
    E = a["mode"].shape[0] if a["mode"].ndim == 2 else -1
    if min(J, F, E) < 1:
        raise PlanFileError(f"{where}: q, contact_point or mode has the wrong rank")
    want = {
        "edge": (K,),
        "object_pos": (K, 3),
        "object_rot": (K, 3, 3),
        "q": (K, J),
        "qd": (K, J),
        "tau": (K, J),
        "contact_point": (K, F, 3),
        "contact_normal": (K, F, 3),
        "contact_force": (K, F, 3),
        "mode": (E, F),
        "nodes_pos": (E + 1, 3),
        "nodes_rot": (E + 1, 3, 3),
    }
    for k, shape in want.items():
        if a[k].shape != shape:
            raise PlanFileError(f"{where}: {k} has shape {a[k].shape}, expected {shape}")
    for k in SAMPLE_KEYS + ("nodes_pos", "nodes_rot"):
        if k != "edge" and a[k].dtype != np.float64:
            raise PlanFileError(f"{where}: {k} must be float64, got {a[k].dtype}")
    for k in ("edge", "mode"):
        if not np.issubdtype(a[k].dtype, np.integer):
            raise PlanFileError(f"{where}: {k} must be integers, got {a[k].dtype}")


def _edge_bounds(edge: np.ndarray, E: int, where: str) -> np.ndarray:
    """(E, 2): each edge's first sample and one past its last; PlanFileError unless the
    samples run through the edges 0 ... E - 1 in order, each with at least two samples."""
    starts = np.searchsorted(edge, np.arange(E), side="left")
    stops = np.searchsorted(edge, np.arange(E), side="right")
    if np.any(np.diff(edge) < 0) or edge[0] != 0 or edge[-1] != E - 1 or np.any(stops - starts < 2):
        raise PlanFileError(
            f"{where}: edge must run through 0 ... {E - 1} in order, at least 2 samples each"
        )
    return np.stack([starts, stops], axis=1).astype(np.int64)
