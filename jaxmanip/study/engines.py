"""Scale-out of a sweep on Ray (the ``cluster`` extra; host only).

``jaxmanip sweep --engine ray [--address ADDR]``: the study's (grid point, seeds) groups run in
Ray actors, one per CPU of the cluster (one per GPU where the cluster has GPUs), each holding a
:class:`~jaxmanip.study.sweep.TaskRunner` that compiles its planner once and moves it between grid
points by ``Planner.set_task``. Records stream back to the driver as each group finishes and the
driver alone appends them to the results file, so they equal the local engine's (up to the wall
times) and ``--resume`` works as with it. Workers get the configuration as data (the resolved
mapping and the hand's URDF text). With ``--cache DIR`` (or ``JAX_COMPILATION_CACHE_DIR``) the
first worker compiles alone and the others load its executable.

Lost workers: Ray restarts a worker whose process died (:data:`RESTARTS` times) and the group it
was planning goes back to the front of the queue; a group counts as done only when its task
returns, so each (point, seed) is recorded once. A group whose worker is lost on each of
:data:`TRIES` tries, or the loss of every worker, stops the sweep with an error (the records
already written stay). docs/studies.md, "Ray".
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections import deque
from pathlib import Path

from ..errors import JaxmanipError

RESTARTS = 4
"""How often Ray restarts a worker whose process was lost; after that the worker is gone and
the sweep goes on with the others."""

TRIES = 3
"""How often a (grid point, seeds) group is tried when its worker is lost while planning it;
a group that loses its worker on every try is reported, not tried again."""


def require_ray():
    try:
        import ray
    except ImportError:
        raise JaxmanipError(
            "--engine ray needs Ray: pip install 'jaxmanip[cluster]' (or pip install ray)"
        ) from None
    return ray


class _Worker:
    """A Ray actor: a TaskRunner built from the driver's resolved config and URDF text."""

    def __init__(self, cfg_data: dict, urdf_xml: str, points, batch: int, replay: bool):
        import tempfile
        import uuid

        self.process = uuid.uuid4().hex  # this process (a restart runs __init__ again)

        from ..xla_flags import apply_cpu_defaults, enable_float64

        apply_cpu_defaults()
        enable_float64()
        import jax

        cache = os.environ.get("JAX_COMPILATION_CACHE_DIR")
        if cache:
            jax.config.update("jax_compilation_cache_dir", cache)
        from ..config import load_model, parse_config
        from .sweep import TaskRunner

        self._dir = tempfile.TemporaryDirectory(prefix="jaxmanip-ray-")
        urdf = Path(self._dir.name) / "hand.urdf"
        urdf.write_text(urdf_xml)
        data = {k: dict(v) for k, v in cfg_data.items()}
        data["hand"]["urdf"] = str(urdf)
        cfg = parse_config(data, "<ray worker>", base=Path(self._dir.name))
        self.runner = TaskRunner(cfg, load_model(cfg), points, batch, replay)
        self.runner.planner_for(cfg)  # compile now, before any task
        self.compile_s = next(iter(self.runner.planners.values())).compile_s

    def ready(self) -> tuple[float, tuple[str, int]]:
        """(seconds the planner took to compile, :meth:`count`)."""
        return self.compile_s, self.count()

    def run(self, point: int, seeds: list[int]) -> tuple[list[dict], tuple[str, int]]:
        """(the group's records, :meth:`count`)."""
        out: list[dict] = []
        self.runner.run(point, seeds, out.append)
        return out, self.count()

    def count(self) -> tuple[str, int]:
        """(this process's id, its compilations so far): the driver sums a worker's
        compilations over its processes, one more after each restart."""
        return self.process, self.runner.compiles


def _env() -> dict:
    keep = ("JAX_COMPILATION_CACHE_DIR", "JAX_PLATFORMS", "XLA_FLAGS")
    return {k: os.environ[k] for k in keep if os.environ.get(k)}


def run_ray(
    cfg,
    points,
    groups,
    batch: int,
    on_result,
    workers: int | None = None,
    address: str | None = None,
    replay: bool = False,
    on_compiled=None,
    on_lost=None,
) -> dict:
    """Run the ``groups`` (``(point index, [seeds])``) on Ray; ``on_result(record)`` here, in
    the driver, as each task's record arrives. Joins the cluster at ``address`` (``None``: a
    local Ray instance for this call, shut down at the end). A lost worker's group is planned
    again by another (module docstring); ``on_lost(message)`` then (default: the message on
    stderr). Returns ``{"workers": n, "compiles": [per-worker compilations, over its
    processes], "lost": tasks lost with their worker and planned again}``."""
    ray = require_ray()
    started = False
    if not ray.is_initialized():
        kw = dict(
            include_dashboard=False,
            log_to_driver=False,
            logging_level="ERROR",
            runtime_env={"env_vars": _env()},
        )
        if address is None:
            kw["num_cpus"] = workers or os.cpu_count() or 1
        try:
            ray.init(address=address, **kw)
        except Exception as e:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ...
            raise JaxmanipError(f"--engine ray: cannot start or join Ray ({e})") from None
        started = True
    actors: list = []
    try:
        res = ray.cluster_resources()
        gpus = int(res.get("GPU", 0))
        n = workers or (gpus or int(res.get("CPU", 1)))
        n = max(1, min(n, len(groups)))
        opts = {"num_gpus": 1} if gpus else {"num_cpus": 1}
        Actor = ray.remote(max_restarts=RESTARTS, **opts)(_Worker)
        cfg_data = cfg.to_dict()
        urdf_xml = Path(cfg.hand.urdf).read_text()
        args = (cfg_data, urdf_xml, points, batch, replay)
        actors.append(Actor.remote(*args))
        try:
            s, _ = ray.get(_ready(actors[0]))
        except Exception as e:  # noqa: BLE001 - a worker's error, one line
            raise JaxmanipError(f"a Ray worker failed: {_short(e)}") from None
        if on_compiled is not None:
            on_compiled(s)
        actors += [Actor.remote(*args) for _ in range(n - 1)]  # from the cache, if one is set
        if on_lost is None:
            on_lost = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
        return _run_groups(ray, actors, points, groups, on_result, on_lost)
    finally:
        for a in actors:  # now, not once the handles go: a worker may be restarting
            with contextlib.suppress(Exception):  # whatever stopped the sweep is the news
                ray.kill(a, no_restart=True)
        if started:
            ray.shutdown()


def _ready(actor):
    """``actor.ready()``, waiting through the actor's restarts: raises only once the actor is
    gone for good (its restarts spent, or its constructor failed)."""
    return actor.ready.options(max_task_retries=-1).remote()


def _run_groups(ray, actors, points, groups, on_result, on_lost) -> dict:
    """Hand out the groups, one at a time to each worker free, and pass their records on as
    each task returns. A task whose worker was lost puts its group back at the front of the
    queue (:data:`TRIES` tries at most) and the worker out until it is back (:func:`_ready`);
    the sweep ends when every group is done, not waiting for a worker still restarting."""
    lost_worker = _lost_worker_errors(ray)
    queue = deque(range(len(groups)))
    tries = [0] * len(groups)
    compiles: list[dict] = [{} for _ in actors]  # per worker: process id -> its compilations
    pending: dict = {}  # ref -> (worker, group index; None while the worker is starting)
    idle: list[int] = []
    lost, gone = 0, ""
    for w, a in enumerate(actors):
        pending[_ready(a)] = (w, None)
    while pending and (queue or any(g is not None for _, g in pending.values())):
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        w, g = pending.pop(ref)
        try:
            value = ray.get(ref)
        except lost_worker as e:
            if g is None:  # the worker is gone for good; the others go on
                gone = type(e).__name__
                continue
            lost += 1
            tries[g] += 1
            task = _task(points, *groups[g])
            if tries[g] >= TRIES:
                raise JaxmanipError(
                    f"{task}: its Ray worker was lost on each of {TRIES} tries "
                    f"({type(e).__name__}); not trying it again"
                ) from None
            on_lost(
                f"a Ray worker was lost ({type(e).__name__}); {task} goes back to the "
                f"queue (try {tries[g] + 1} of {TRIES})"
            )
            queue.appendleft(g)
            pending[_ready(actors[w])] = (w, None)  # back once restarted
        except Exception as e:  # noqa: BLE001 - the task's own error (RayTaskError), one line
            on = f" on {_task(points, *groups[g])}" if g is not None else ""
            raise JaxmanipError(f"a Ray worker failed{on}: {_short(e)}") from None
        else:
            out, (process, n) = value  # ready: (seconds, count); run: (records, count)
            compiles[w][process] = n
            if g is not None:
                for rec in out:
                    on_result(rec)
            idle.append(w)
        while queue and idle:
            w, g = idle.pop(0), queue.popleft()
            pending[actors[w].run.remote(*groups[g])] = (w, g)
    if queue:
        raise JaxmanipError(
            f"every Ray worker was lost, their restarts spent ({gone}); {len(queue)} of "
            f"{len(groups)} groups of seeds not planned (--resume continues)"
        )
    return {
        "workers": len(actors),
        "compiles": [sum(c.values()) for c in compiles],
        "lost": lost,
    }


def _lost_worker_errors(ray) -> tuple:
    """Ray's exceptions for a task whose process (or its node, with the task's results) is
    gone; not the task's own error."""
    return (
        ray.exceptions.RayActorError,
        ray.exceptions.WorkerCrashedError,
        ray.exceptions.ObjectLostError,
    )


def _task(points, point: int, seeds) -> str:
    """A group for a message: ``grid point 1 (contact.friction=0.45), seeds 4, 5``, or just
    ``seed 4`` in a sweep of the config as it is."""
    over = ", ".join(f"{k}={v}" for k, v in points[point].items())
    where = f"grid point {point} ({over}), " if over else ""
    return where + ("seeds " if len(seeds) > 1 else "seed ") + ", ".join(map(str, seeds))


def _short(e: Exception) -> str:
    text = str(e).strip().splitlines()
    tail = [ln for ln in text if ln.strip()][-1:] or [type(e).__name__]
    return tail[0]
