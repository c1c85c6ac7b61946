"""Scale-out of a sweep on Ray (the ``cluster`` extra; host only).

``jaxmanip sweep --engine ray [--address ADDR]``: the study's (grid point, seeds) groups run in
Ray actors, one per CPU of the cluster (one per GPU where the cluster has GPUs), each holding a
:class:`~jaxmanip.sweep.TaskRunner` that compiles its planner once and moves it between grid
points by ``Planner.set_task``. Records stream back to the driver as each group finishes; the
driver alone appends them to the results file, so an interrupted sweep loses nothing and
``--resume`` works as with the local engine. A plan depends on its task only, so the records
equal the local engine's (up to the wall times).

Workers get the configuration as data (the resolved mapping and the hand's URDF text), so they
need no access to the driver's files. Compilation: with ``--cache DIR`` (or
``JAX_COMPILATION_CACHE_DIR``) the workers use that persistent cache; the first worker compiles
alone and the others start once it has, to load the executable rather than compile it again.
On a cluster, DIR must be a path every node can reach (a shared file system), else each node
compiles for itself.
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import JaxmanipError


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

        from .xla_flags import apply_cpu_defaults

        apply_cpu_defaults()
        import jax

        jax.config.update("jax_enable_x64", True)
        cache = os.environ.get("JAX_COMPILATION_CACHE_DIR")
        if cache:
            jax.config.update("jax_compilation_cache_dir", cache)
        from .config import load_model, parse_config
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

    def ready(self) -> float:
        return self.compile_s

    def run(self, point: int, seeds: list[int]) -> list[dict]:
        out: list[dict] = []
        self.runner.run(point, seeds, out.append)
        return out

    def compiles(self) -> int:
        return self.runner.compiles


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
) -> dict:
    """Run the ``groups`` (``(point index, [seeds])``) on Ray; ``on_result(record)`` here, in
    the driver, as each task's record arrives. Joins the cluster at ``address`` (``None``: a
    local Ray instance for this call, shut down at the end). Returns ``{"workers": n,
    "compiles": [per-worker compilations]}``."""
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
    try:
        res = ray.cluster_resources()
        gpus = int(res.get("GPU", 0))
        n = workers or (gpus or int(res.get("CPU", 1)))
        n = max(1, min(n, len(groups)))
        opts = {"num_gpus": 1} if gpus else {"num_cpus": 1}
        Actor = ray.remote(**opts)(_Worker)
        cfg_data = cfg.to_dict()
        urdf_xml = Path(cfg.hand.urdf).read_text()
        args = (cfg_data, urdf_xml, points, batch, replay)
        actors = [Actor.remote(*args)]
        try:
            s = ray.get(actors[0].ready.remote())
        except Exception as e:  # noqa: BLE001 - a worker's error, one line
            raise JaxmanipError(f"a Ray worker failed: {_short(e)}") from None
        if on_compiled is not None:
            on_compiled(s)
        actors += [Actor.remote(*args) for _ in range(n - 1)]  # from the cache, if one is set
        queue = list(groups)
        pending = {}
        for a in actors:
            if queue:
                pending[a.run.remote(*queue.pop(0))] = a
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            a = pending.pop(ref)
            try:
                records = ray.get(ref)
            except Exception as e:  # noqa: BLE001
                raise JaxmanipError(f"a Ray worker failed: {_short(e)}") from None
            for rec in records:
                on_result(rec)
            if queue:
                pending[a.run.remote(*queue.pop(0))] = a
        compiles = ray.get([a.compiles.remote() for a in actors])
        return {"workers": len(actors), "compiles": compiles}
    finally:
        if started:
            ray.shutdown()


def _short(e: Exception) -> str:
    text = str(e).strip().splitlines()
    tail = [ln for ln in text if ln.strip()][-1:] or [type(e).__name__]
    return tail[0]
