"""Studies: grids of config overrides x seeds (jaxmanip/study/points.py), the task runner that
moves one compiled planner between grid points, resume per (point, seed), and the Ray engine
(jaxmanip/study/engines.py) against the local one."""

from __future__ import annotations

import dataclasses
import json
import shutil

import pytest
from _planner_cases import CFG, MODEL, lowered_during, run_cli, write_config
from hypothesis import given
from hypothesis import strategies as st

from jaxmanip.errors import ConfigError, JaxmanipError
from jaxmanip.study.points import (
    config_hash,
    grid,
    parse_set,
    parse_tasks,
    point_key,
    point_runs,
    resolve,
    task_groups,
)

# --------------------------------------------------------------------------------------------
# Grids
# --------------------------------------------------------------------------------------------

floats = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@given(st.lists(floats, min_size=1, max_size=5))
def test_set_values_round_trip(vals):
    key, got = parse_set("contact.friction=" + ",".join(repr(v) for v in vals))
    assert key == "contact.friction" and got == vals


def test_set_value_kinds():
    assert parse_set("planner.sampling=geodesic,paper") == (
        "planner.sampling",
        ["geodesic", "paper"],
    )
    assert parse_set('planner.sampling="geodesic"') == ("planner.sampling", ["geodesic"])
    assert parse_set("trajectory.random_dT=true,false")[1] == [True, False]
    assert parse_set("task.goal_translation=[0.01, 0, 0],[0, 0.02, 0]")[1] == [
        [0.01, 0, 0],
        [0, 0.02, 0],
    ]


@pytest.mark.parametrize(
    "text, needle",
    [
        ("friction", "expected SECTION.KEY=V1,V2"),
        ("friction=1", "expected SECTION.KEY"),
        ("contact.friction=1,,2", "empty value"),
        ("contact.friction=[1,", "cannot read the value"),
    ],
)
def test_bad_set_specs(text, needle):
    with pytest.raises(JaxmanipError, match=needle):
        parse_set(text)


def test_grid_is_the_product_and_validated():
    pts = grid(CFG, ["contact.friction=0.4,0.5", "planner.goal_bias=0,0.2,0.5"])
    assert len(pts) == 6
    assert {(p["contact.friction"], p["planner.goal_bias"]) for p in pts} == {
        (f, b) for f in (0.4, 0.5) for b in (0, 0.2, 0.5)
    }
    assert grid(CFG) == [{}]
    with pytest.raises(ConfigError, match="contact.friction: must be > 0"):
        grid(CFG, ["contact.friction=0.5,-1"])
    with pytest.raises(ConfigError, match="contact.frictoin: unknown key"):
        grid(CFG, ["contact.frictoin=0.5"])
    with pytest.raises(ConfigError, match="nosuch.key: unknown section"):
        grid(CFG, ["nosuch.key=1"])
    with pytest.raises(JaxmanipError, match="given twice"):
        grid(CFG, ["contact.friction=0.5", "contact.friction=0.4"])


def test_random_tasks_come_from_the_tasks_section():
    cfg = dataclasses.replace(
        CFG, tasks=dataclasses.replace(CFG.tasks, angle_deg=(20.0, 25.0), translation=0.01)
    )
    pts = grid(cfg, ["contact.friction=0.4,0.5"], "random:5:3")
    assert len(pts) == 10
    for p in pts:
        assert 20.0 <= p["task.goal_angle_deg"] <= 25.0
        assert max(abs(x) for x in p["task.goal_translation"]) <= 0.01
        assert abs(sum(x * x for x in p["task.goal_axis"]) - 1) < 1e-12
    assert pts == grid(cfg, ["contact.friction=0.4,0.5"], "random:5:3")  # deterministic
    assert pts != grid(cfg, ["contact.friction=0.4,0.5"], "random:5:4")
    assert parse_tasks("random:7") == (7, 0)
    for bad in ("random", "random:x", "grid:3", "random:0", "random:2:-1"):
        with pytest.raises(JaxmanipError, match="--tasks"):
            parse_tasks(bad)
    with pytest.raises(JaxmanipError, match="both set the goal"):
        grid(cfg, ["task.goal_angle_deg=10"], "random:2")


def test_config_hash_follows_values_not_paths(tmp_path):
    h = config_hash(CFG)
    assert h == config_hash(resolve(CFG, {}))
    assert h != config_hash(resolve(CFG, {"contact.friction": 0.45}))
    assert h == config_hash(resolve(CFG, {"contact.friction": CFG.contact.friction}))
    copy = tmp_path / "hand.urdf"
    shutil.copy(CFG.hand.urdf, copy)
    moved = dataclasses.replace(CFG, hand=dataclasses.replace(CFG.hand, urdf=str(copy)))
    assert config_hash(moved) == h
    copy.write_text(copy.read_text().replace('effort="1.0"', 'effort="1.5"'))
    assert config_hash(moved) != h


def test_point_keys_identify_points():
    a = {"contact.friction": 0.4, "planner.goal_bias": 0.2}
    b = {"planner.goal_bias": 0.2, "contact.friction": 0.4}
    assert point_key(a) == point_key(b) and point_key({}) == "{}"
    assert point_key(a) != point_key({"contact.friction": 0.4})
    groups = task_groups([{}, a], [3, 5, 8], 2, {(point_key(b), 5)})
    assert groups == [(0, [3, 5]), (0, [8]), (1, [3, 8])]


# --------------------------------------------------------------------------------------------
# One compiled planner for every grid point
# --------------------------------------------------------------------------------------------


@given(
    st.lists(st.integers(0, 3), max_size=12),
    st.integers(1, 5),
    st.sets(st.tuples(st.integers(0, 3), st.integers(0, 6)), max_size=8),
)
def test_point_runs_join_a_points_groups_in_order(which, batch, skip):
    """One run per grid point, its seeds those of the point's groups in their order: what
    task_groups deals out, nothing lost, duplicated or moved to another point."""
    points = [{"planner.goal_bias": 0.1 * i} for i in sorted(set(which))] or [{}]
    seeds = list(range(7))
    done = {(point_key(points[i]), s) for i, s in skip if i < len(points)}
    groups = task_groups(points, seeds, batch, done)
    runs = point_runs(groups)
    assert [i for i, _ in runs] == sorted({i for i, _ in groups})  # point-major, one run each
    for i, run in runs:
        assert run == [s for j, g in groups if j == i for s in g]
        assert run == [s for s in seeds if (point_key(points[i]), s) not in done]
    assert all(run for _, run in runs)


def test_a_worker_takes_its_points_seeds_one_task_at_a_time():
    """A sweep worker's seeds of one grid point (_point_seeds): the first task's, then each
    next task of the same point read from the shared queue only when asked for; the first task
    of another point (or the stop mark) is left for the next run, not lost."""
    import queue

    from jaxmanip.study.sweep import _point_seeds

    tasks: queue.Queue = queue.Queue()
    for t in [(0, [5]), (0, [6]), (1, [7]), (1, [8]), None]:
        tasks.put(t)
    stash: list = []
    seeds = _point_seeds(tasks, (0, [3, 4]), stash)
    assert [next(seeds), next(seeds)] == [3, 4] and tasks.qsize() == 5  # nothing read yet
    assert next(seeds) == 5 and tasks.qsize() == 4  # one task read, when asked for
    assert list(seeds) == [6] and stash == [(1, [7])] and tasks.qsize() == 2
    stash2: list = []
    assert list(_point_seeds(tasks, stash[0], stash2)) == [7, 8] and stash2 == [None]


def test_a_runs_seed_queue_draws_an_iterator_only_when_asked():
    """Planner.run's seeds (tree._SeedQueue): a list's in order with its length; an iterator
    drawn one seed per take, never again once it is exhausted (a worker's queue would block)."""
    from jaxmanip.planning.tree import _SeedQueue

    q = _SeedQueue([4, 2, 9])
    assert len(q) == 3 and [q.take(), q.take()] == [4, 2] and len(q) == 1
    assert [q.take(), q.take(), q.take()] == [9, None, None] and q.taken == [4, 2, 9]

    drawn = []

    def seeds():
        for s in (7, 1):
            drawn.append(s)
            yield s
        drawn.append("end")

    class Once:  # an iterator that fails if read again after its end
        def __init__(self):
            self.it, self.ended = seeds(), False

        def __iter__(self):
            return self

        def __next__(self):
            assert not self.ended, "read again after its end"
            try:
                return next(self.it)
            except StopIteration:
                self.ended = True
                raise

    q = _SeedQueue(Once())
    assert len(q) == 0 and drawn == []
    assert q.take() == 7 and drawn == [7]
    assert q.take() == 1 and q.take() is None and q.take() is None
    assert drawn == [7, 1, "end"] and q.taken == [7, 1]


@pytest.mark.slow
def test_grid_points_share_one_compiled_planner():
    """Points that differ only in traced numbers (friction, goal, search options) run on the
    planner compiled for the first: nothing is lowered again, and each record carries its
    point's overrides and hash."""
    from jaxmanip.study.sweep import TaskRunner

    points = grid(CFG, ["contact.friction=0.5,0.45", "planner.goal_bias=0,0.2"])
    runner = TaskRunner(CFG, MODEL, points, batch=1)
    recs: list[dict] = []
    runner.run(0, [0], recs.append)  # compiles
    _, lowered = lowered_during(lambda: [runner.run(i, [0], recs.append) for i in (1, 2, 3)])
    assert lowered == [], lowered
    assert runner.compiles == 1
    assert [r["overrides"] for r in recs] == points
    assert len({r["config_hash"] for r in recs}) == 4
    assert recs[0]["config_hash"] == config_hash(CFG)


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------


def test_cli_refuses_a_bad_grid_before_planning(tmp_path):
    cfg = write_config(tmp_path)
    out = tmp_path / "r.jsonl"
    for args, needle in (
        (["--set", "contact.friction=0.5,-1"], "contact.friction: must be > 0"),
        (["--set", "planner.samplin=paper"], "planner.samplin: unknown key"),
        (["--tasks", "random:x"], "--tasks"),
        (["--address", "auto"], "--address needs --engine ray"),
    ):
        r = run_cli(["sweep", "--config", cfg, "--seeds", "0:2", "--out", out, *args])
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], r.stderr
        assert not out.exists()


@pytest.mark.slow
def test_cli_grid_resumes_per_point(tmp_path):
    """A grid sweep writes one record per (point, seed) with its overrides; resumed with a
    larger grid it plans only the new points."""
    cfg = write_config(tmp_path)
    out = tmp_path / "r.jsonl"
    # no --cache of its own: the session's persistent compilation cache (tests/conftest.py,
    # inherited by the CLI) serves the planner; a fresh --cache folder compiled it cold once
    # more (~40 s on 2 cores). --cache with a fresh folder: test_cli_planner's worker sweep.
    r = run_cli([
        "sweep", "--config", cfg, "--seeds", "0", "--out", out,
        "--set", "planner.goal_bias=0",
    ])  # fmt: skip
    assert r.returncode == 0, r.stderr
    r = run_cli([
        "sweep", "--config", cfg, "--seeds", "0", "--out", out, "--resume",
        "--set", "planner.goal_bias=0,0.3",
    ])  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "resuming: 1 of 2 tasks" in r.stderr
    recs = [json.loads(x) for x in out.read_text().splitlines() if x.strip()]
    assert [rec["overrides"] for rec in recs] == [
        {"planner.goal_bias": 0},
        {"planner.goal_bias": 0.3},
    ]
    assert recs[0]["config_hash"] != recs[1]["config_hash"]
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["points"] == 2 and summary["tasks"] == 2
    assert "planner.goal_bias=0.3" in r.stdout


# --------------------------------------------------------------------------------------------
# Ray
# --------------------------------------------------------------------------------------------


def _timeless(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in ("time_s", "compile_s")}


@pytest.mark.slow
def test_ray_engine_records_equal_the_local_engines(tmp_path):
    """On a local Ray instance (started and shut down here), 2 workers plan a 2 x 2 grid: the
    records equal the local engine's (wall times aside), the first worker compiled once and no
    worker more than once (the second may still be loading the program when the grid is done:
    the sweep does not wait for it, and its count is then 0)."""
    pytest.importorskip("ray")
    from jaxmanip.study.engines import run_ray
    from jaxmanip.study.sweep import TaskRunner

    points = grid(CFG, ["contact.friction=0.5,0.45"])
    seeds = [0, 1]
    groups = task_groups(points, seeds, 1)
    local: list[dict] = []
    runner = TaskRunner(CFG, MODEL, points, batch=1)
    for point, group in groups:
        runner.run(point, group, local.append)
    remote: list[dict] = []
    info = run_ray(CFG, points, groups, 1, remote.append, workers=2)
    assert info["workers"] == 2 and info["compiles"][0] == 1 and max(info["compiles"]) == 1
    assert info["lost"] == 0
    key = lambda r: (point_key(r["overrides"]), r["seed"])  # noqa: E731
    assert sorted(map(key, remote)) == sorted(map(key, local))
    by_key = {key(r): _timeless(r) for r in local}
    for r in remote:
        assert _timeless(r) == by_key[key(r)]
    import ray

    assert not ray.is_initialized()  # the local instance is shut down again


def test_ray_engine_needs_ray(monkeypatch):
    """Without Ray installed the engine is refused in one line, naming the extra."""
    import builtins

    from jaxmanip.study import engines

    real_import = builtins.__import__

    def no_ray(name, *a, **kw):
        if name == "ray":
            raise ImportError("no ray")
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(JaxmanipError, match="pip install 'jaxmanip\\[cluster\\]'"):
        engines.require_ray()


# --------------------------------------------------------------------------------------------
# jaxmanip report
# --------------------------------------------------------------------------------------------


@given(st.integers(0, 200), st.integers(1, 200))
def test_wilson_interval(k, n):
    from jaxmanip.study.points import wilson

    k = min(k, n)
    lo, hi = wilson(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo2, hi2 = wilson(n - k, n)  # symmetric in successes and failures
    assert abs(lo2 - (1 - hi)) < 1e-12 and abs(hi2 - (1 - lo)) < 1e-12
    if n >= 4:  # more tasks, a narrower interval
        lo4, hi4 = wilson(4 * k, 4 * n)
        assert hi4 - lo4 < hi - lo


def _wilson_reference(k, n, conf=0.95):
    """The Wilson score interval from its definition, independently of jaxmanip.study: the p
    with |k/n - p| = z sqrt(p (1 - p) / n), the two roots of a quadratic in p, z the normal
    quantile of (1 + conf) / 2 from the standard library."""
    import math
    from statistics import NormalDist

    z = NormalDist().inv_cdf((1 + conf) / 2)
    ph = k / n
    # (1 + z^2/n) p^2 - (2 ph + z^2/n) p + ph^2 = 0
    a, b, c = 1 + z * z / n, -(2 * ph + z * z / n), ph * ph
    disc = math.sqrt(b * b - 4 * a * c)
    return (-b - disc) / (2 * a), (-b + disc) / (2 * a)


# Published 95 % Wilson intervals, to the 4 decimals printed: Newcombe (1998), "Two-sided
# confidence intervals for the single proportion", Stat. Med. 17:857, Table I, method 3 (the
# score interval without continuity correction); 8/10, 0/10, 10/10 from the definition, as
# scipy.stats.binomtest(k, n).proportion_ci(method="wilson") gives them.
WILSON_PUBLISHED = {
    (81, 263): (0.2553, 0.3662),
    (15, 148): (0.0624, 0.1605),
    (0, 20): (0.0, 0.1611),
    (1, 29): (0.0061, 0.1718),
    (8, 10): (0.4902, 0.9433),
    (0, 10): (0.0, 0.2775),
    (10, 10): (0.7225, 1.0),
}


@pytest.mark.parametrize("k, n", sorted(WILSON_PUBLISHED))
def test_wilson_interval_known_values(k, n):
    """The interval's numbers: the published ones to their 4 decimals, and the definition's
    (z = the 97.5 % normal quantile, 1.959963985) to 1e-7 (a z rounded to 1.96 moves them by
    ~5e-6); the ends exactly 0 and 1 at k = 0 and k = n."""
    from jaxmanip.study.points import wilson

    lo, hi = wilson(k, n)
    want_lo, want_hi = WILSON_PUBLISHED[k, n]
    assert abs(lo - want_lo) <= 5e-5 and abs(hi - want_hi) <= 5e-5, (lo, hi)
    ref_lo, ref_hi = _wilson_reference(k, n)
    assert abs(lo - ref_lo) < 1e-7 and abs(hi - ref_hi) < 1e-7, (lo, hi, ref_lo, ref_hi)
    assert (lo == 0.0) == (k == 0) and (hi == 1.0) == (k == n)
    assert wilson(0, 0) == (0.0, 1.0)


def test_wilson_interval_agrees_with_scipy():
    """A third implementation: SciPy's Wilson interval (exact normal quantile), to 1e-7."""
    stats = pytest.importorskip("scipy.stats")
    from jaxmanip.study.points import wilson

    for k, n in [*WILSON_PUBLISHED, (3, 7), (199, 200), (1, 1)]:
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        lo, hi = wilson(k, n)
        assert abs(lo - ci.low) < 1e-7 and abs(hi - ci.high) < 1e-7, (k, n, lo, hi, ci)


def test_wilson_interval_other_levels():
    """``z`` sets the level: z = 1.644854 (90 %) and 2.575829 (99 %) give the definition's."""
    from jaxmanip.study.points import wilson

    for conf, z in ((0.90, 1.644854), (0.99, 2.575829)):
        for k, n in ((8, 10), (3, 50), (81, 263)):
            got, ref = wilson(k, n, z=z), _wilson_reference(k, n, conf)
            assert max(abs(g - r) for g, r in zip(got, ref, strict=True)) < 1e-6, (conf, k, n)


def _synthetic_records(rng_seed=0):
    import numpy as np

    rng = np.random.default_rng(rng_seed)
    recs = []
    for angle in (10.0, 30.0, 50.0):
        for tr in (0.0, 0.02):
            for seed in range(5):
                ok = bool(rng.uniform() < 1 - angle / 60)
                recs.append(
                    {
                        "seed": seed,
                        "success": ok,
                        "time_s": float(rng.uniform(0.5, 20)),
                        "candidates": int(rng.integers(1, 300)),
                        "stop": "goal" if ok else "max_iterations",
                        "overrides": {
                            "task.goal_angle_deg": angle,
                            "task.goal_translation": [tr, 0.0, 0.0],
                        },
                        "diagnosis": {
                            "stop": "goal" if ok else "max_iterations",
                            "rejections": {
                                "near -> rand": {"RRR": {"joint limit": 3, "ok": 2}},
                                "-> goal": {"RSR": {"force": 4}},
                            },
                        },
                    }
                )
    return recs


def test_report_groups_and_reasons():
    from jaxmanip.study.points import summarise

    recs = _synthetic_records()
    rows = summarise(recs)
    assert len(rows) == 6 and sum(r["tasks"] for r in rows) == len(recs)
    for r in rows:
        lo, hi = r["ci95"]
        assert lo <= r["rate"] <= hi
        fails = r["tasks"] - r["successes"]
        assert r["reasons"].get("joint limit", 0) == 3 * fails
        assert r["reasons"].get("force", 0) == 4 * fails
        assert r["reasons"].get("stop: max_iterations", 0) == fails
        assert "ok" not in r["reasons"]
    by = summarise(recs, "task.goal_angle_deg")
    assert [r["group"] for r in by] == [f"task.goal_angle_deg={a:g}" for a in (10, 30, 50)]
    assert all(r["tasks"] == 10 for r in by)
    assert sum(r["successes"] for r in by) == sum(r["successes"] for r in rows)


def test_report_cli(tmp_path):
    recs = _synthetic_records()
    res = tmp_path / "r.jsonl"
    res.write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"seed": 1, "succ')  # torn tail
    out = tmp_path / "figs"
    r = run_cli([
        "report", res, "--out", out, "--size", "640x480", "--rerun", tmp_path / "s.rrd",
        "--json", tmp_path / "s.json",
    ])  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "task.goal_angle_deg=50, task.goal_translation=[0.02, 0, 0]" in r.stdout
    import matplotlib.image as mpimg

    for name in ("capability", "times", "reasons"):
        img = mpimg.imread(out / f"{name}.png")
        assert img.shape[:2] == (480, 640)
    groups = json.loads((tmp_path / "s.json").read_text())["groups"]
    assert sum(g["tasks"] for g in groups) == len(recs)
    import rerun as rr

    reader = rr.chunk.RrdReader(str(tmp_path / "s.rrd"))
    (store,) = reader.recordings()
    paths = {c.entity_path for c in reader.stream(store=store).to_chunks()}
    assert {"/capability", "/times", "/reasons"} <= paths
    # bad input: one line, exit 2
    for args, needle in (
        (["nope.jsonl"], "results file not found"),
        ([res, "--by", "task.goal_axis"], "no record overrides it"),
    ):
        r = run_cli(["report", *args])
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert needle in r.stderr


def test_diagnosis_says_stalled_and_the_regions_reached():
    """A stalled run's diagnosis names the key and its value, and the goal regions the tree
    reached (only those)."""
    from jaxmanip.study.report import format_diagnosis
    from jaxmanip.study.tasks import with_overrides

    cfg = with_overrides(CFG, {"planner.stall_candidates": 40})
    d = {
        "stop": "stalled",
        "closest": {"node": 3, "rho": 0.01, "distance_m": 0.004, "angle_deg": 3.0},
        "within": {"exact": False, "2 mm / 2 deg": False, "5 mm / 5 deg": True},
        "rejections": {},
    }
    text = format_diagnosis(d, cfg)
    assert (
        "no plan found: the tree came no closer to the goal over planner.stall_candidates = 40"
        in (text)
    )
    assert "goal regions the tree reached: 5 mm / 5 deg" in text and "2 mm" not in text
