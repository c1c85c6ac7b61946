"""The searches behind one interface: :func:`make_planner` builds the one a config names
(``planner.search``: "path", :class:`~jaxmanip.planning.path_search.PathPlanner`; "tree" or
"paper", :class:`~jaxmanip.planning.tree.Planner`) and :func:`plan` plans seeds with it. Both
planners take ``(cfg, model, batch)``, answer ``run(seeds, on_done, on_step, explain)`` with a
:class:`~jaxmanip.planning.plan_result.PlanResult` per seed, and move to another task with
``set_task``. Host-side.
"""

from __future__ import annotations

from collections.abc import Iterable

from ..config import Config
from ..kernels.hand import HandModel
from .path_search import PathPlanner
from .plan_result import PlanResult
from .tree import Planner

__all__ = ["make_planner", "plan"]


def make_planner(cfg: Config, model: HandModel, batch: int = 1) -> Planner | PathPlanner:
    """The planner of ``cfg``'s ``planner.search``, compiled for ``model``; ``batch``: the
    tree's trees in lockstep (the path search batches its frontier's edges instead).
    Host-side (compiles the planner's programs)."""
    if cfg.planner.search == "path":
        return PathPlanner(cfg, model, batch)
    return Planner(cfg, model, batch)


def plan(
    cfg: Config, model: HandModel, seeds: Iterable[int] = (0,), batch: int | None = None, **kw
) -> list[PlanResult]:
    """Plan each seed with the search ``cfg`` names (Python API): ``make_planner(cfg, model,
    batch).run(seeds, **kw)``; ``batch`` (the tree's) defaults to all seeds; ``kw``: those of
    ``run``. Returns a :class:`PlanResult` per seed, in seed order. Host-side (compiles on each
    call; keep a planner to plan again)."""
    seeds = list(seeds)
    return make_planner(cfg, model, batch=batch or len(seeds)).run(seeds, **kw)
