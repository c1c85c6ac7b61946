"""Other objects (issue 10): an ellipsoid of other radii, its initial position left out of the
config and taken from the grasp solve (grasp.resolve_task), planned end to end and the plan file
checked (slow: compiles the local planner for a batch of 1).

Shapes (the paper task with rotations sampled within +-45 deg, tests/_planner_cases.py):
- (0.18, 0.18, 0.15): a body of revolution about z like the paper's, resolved on the z axis at
  0.3417 m with every plate touching at its centre; seed 1 plans through subgoals with a mode
  switch (RRR, RRR, RSR);
- (0.22, 0.18, 0.15): three different semi-axes, resolved off the axis at (-0.0018, 0, 0.3435)
  with the contacts up to 2.3 cm from the plate centres (least-squares placement); here the direct
  edge init -> goal is reachable under RRR (the paper shape's is not).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from _planner_cases import CFG, MODEL

from jaxmanip import (
    Config,
    Planner,
    PlanResult,
    check_plan,
    initial_grasp,
    plan_arrays,
    read_plan,
    resolve_task,
    write_plan,
)
from jaxmanip.planning.grasp import Grasp

pytestmark = pytest.mark.slow

SHAPES = {"revolution": ((0.18, 0.18, 0.15), 1), "triaxial": ((0.22, 0.18, 0.15), 0)}


@dataclasses.dataclass(frozen=True)
class Planned:
    """One shape planned: the config without its initial position (``bare``) and resolved
    (``cfg``), the seed, the planner's result, the plan file (None without a plan), the grasp of
    initial_grasp on ``bare`` and the planner's own."""

    bare: Config
    cfg: Config
    seed: int
    result: PlanResult
    path: Path | None
    grasp: Grasp
    planner_grasp: Grasp


@pytest.fixture(scope="module", params=sorted(SHAPES))
def planned(request, tmp_path_factory) -> Planned:
    radii, seed = SHAPES[request.param]
    bare = dataclasses.replace(
        CFG,
        object=dataclasses.replace(CFG.object, radii=radii),
        task=dataclasses.replace(CFG.task, init_position=None),
    )
    cfg = resolve_task(bare, MODEL)
    planner = Planner(cfg, MODEL, batch=1)
    (result,) = planner.run([seed])
    path = None
    if result.success:
        path = tmp_path_factory.mktemp("plan") / f"{request.param}.npz"
        write_plan(path, plan_arrays(result, cfg, MODEL))
    # (module fixtures run outside the tests' strict dtype promotion: compiled programs reused)
    return Planned(bare, cfg, seed, result, path, initial_grasp(bare, MODEL), planner.grasp)


def test_plans(planned):
    bare, cfg, seed, result = planned.bare, planned.cfg, planned.seed, planned.result
    grasp, planner_grasp = planned.grasp, planned.planner_grasp
    assert cfg.task.init_position is not None and cfg.object.radii == bare.object.radii
    assert result.success, result.counts()
    assert result.seed == seed and result.edges == len(result.mode_sequence)
    # the plan starts at the resolved position, in the initial grasp's hand state
    np.testing.assert_allclose(result.path[0].object_pos[0], cfg.task.init_position)
    assert grasp.feasible
    np.testing.assert_array_equal(grasp.q, planner_grasp.q)
    np.testing.assert_allclose(result.path[0].q[0], grasp.q, atol=1e-12)


def test_plan_file_checks(planned):
    cfg, path = planned.cfg, planned.path
    assert path is not None
    plan = read_plan(path)
    assert tuple(plan.meta.config["task"]["init_position"]) == pytest.approx(cfg.task.init_position)
    assert plan.meta.model.object_radii == pytest.approx(cfg.object.radii)
    checks = check_plan(plan)
    assert all(c.ok for c in checks), "\n".join(c.line() for c in checks)
    assert len(checks) >= 12
