"""The Ray engine (jaxmanip/study/engines.py) outlives lost workers: a worker process killed mid-sweep
(SIGKILL) has its group planned again by another worker, every (point, seed) recorded once and
equal to an undisturbed sweep's; a group that kills its worker on every try is reported by
name after ``engines.TRIES`` tries; the loss of every worker ends the sweep with an error.

The end-to-end test (slow) runs the command line and kills a real planner worker from outside.
The scheduling tests run a stand-in worker instead (a class defined here, shipped to Ray by
value in place of ``engines._Worker``: no planner to compile, seconds a test) on one local Ray
instance they share."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from _planner_cases import CFG

from jaxmanip.errors import JaxmanipError
from jaxmanip.study import engines
from jaxmanip.study.points import grid, point_key, task_groups

pytest.importorskip("ray")

# --------------------------------------------------------------------------------------------
# End to end: jaxmanip sweep --engine ray, a planner worker killed from outside (first in the
# file, so that the stand-in tests' Ray instance is not up beside it)
# --------------------------------------------------------------------------------------------


def _descendants() -> list[int]:
    """The processes below this one (Linux ``/proc``): the CLI, its raylet, the workers."""
    children: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(name))
    out, todo = [], [os.getpid()]
    while todo:
        kids = children.get(todo.pop(), [])
        out += kids
        todo += kids
    return out


def _planning_workers() -> list[int]:
    """The pids of this test's Ray planner workers planning a task now: titled
    ``ray::_Worker.run`` (``ray::_Worker`` when idle, ``ray::_Worker.__init__`` while
    compiling)."""
    out = []
    for pid in _descendants():
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                title = f.read().split(b"\0")[0].strip()
        except OSError:
            continue
        if title == b"ray::_Worker.run":
            out.append(pid)
    return out


def _records(path) -> dict[int, dict]:
    """A sweep's records by seed, wall times aside; no seed twice."""
    recs = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    out = {
        r["seed"]: {k: v for k, v in r.items() if k not in ("time_s", "compile_s")} for r in recs
    }
    assert len(out) == len(recs), "a seed recorded twice"
    return out


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the Ray workers in /proc (Linux)")
def test_a_ray_sweep_outlives_a_worker_killed_mid_way(tmp_path, sweep_1to4):
    """``jaxmanip sweep --engine ray --workers 2`` over 3 seeds; after the first record, a worker
    planning the next is SIGKILLed. The sweep exits 0 with each seed recorded once, the
    records equal to an undisturbed sweep's (the local engine's at the CPU's default batch 1:
    tests/conftest.py's sweep_1to4, made once per session, test_cli_planner's reference too;
    run beside the Ray one before), wall times aside."""
    cfg, r_calm, calm = sweep_1to4  # its config path: records name it
    assert r_calm.returncode == 0, r_calm.stderr[-3000:]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    sweep = [sys.executable, "-m", "jaxmanip", "sweep", "--config", str(cfg), "--seeds", "1:4"]
    out, log = tmp_path / "ray.jsonl", tmp_path / "ray.txt"
    with open(log, "w") as err:
        ray_argv = [*sweep, "--engine", "ray", "--workers", "2", "--out", str(out)]
        proc = subprocess.Popen(ray_argv, stdout=subprocess.DEVNULL, stderr=err, env=env)
        try:
            killed, deadline = None, time.time() + 600
            while killed is None and time.time() < deadline and proc.poll() is None:
                victims = _planning_workers() if out.exists() and out.stat().st_size else []
                if victims:
                    n_before = out.read_text().count("\n")
                    os.kill(victims[0], signal.SIGKILL)
                    killed = victims[0]
                time.sleep(0.05)
            assert killed is not None, "no worker was found planning after the first record"
            rc = proc.wait(timeout=600)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert rc == 0, log.read_text()[-3000:]
    assert n_before < 3, "the sweep had finished before the kill"
    assert "a Ray worker was lost" in log.read_text(), log.read_text()[-3000:]
    assert "tasks planned again after a lost worker" in log.read_text()  # the closing summary
    got, want = _records(out), _records(calm)
    assert sorted(got) == [1, 2, 3]
    assert got == want


# --------------------------------------------------------------------------------------------
# The scheduling, with a stand-in worker
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray instance (2 CPUs) for the stand-in tests; ``run_ray`` joins it."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


def _stand_in(kill, delay: float = 0.2):
    """A stand-in for ``engines._Worker``: records ``{"seed", "overrides"}``, one compilation
    per process (its pid for an id); ``kill(seeds)`` true makes it SIGKILL its own process
    instead."""

    class StandIn:
        def __init__(self, cfg_data, urdf_xml, points, batch, replay):
            self.points = points

        def ready(self):
            return 0.0, (os.getpid(), 1)

        def run(self, point, seeds):
            time.sleep(delay)  # both workers get a share
            if kill(seeds):
                os.kill(os.getpid(), signal.SIGKILL)
            recs = [{"seed": s, "overrides": dict(self.points[point])} for s in seeds]
            return recs, (os.getpid(), 1)

    return StandIn


def _once(marker, seed):
    """A ``kill`` for :func:`_stand_in`: true the first time ``seed`` is planned (a marker file
    remembers it across the worker's processes)."""

    def kill(seeds):
        if seed in seeds and not os.path.exists(marker):
            open(marker, "w").close()
            return True
        return False

    return kill


def _keys(recs):
    return sorted((point_key(r.get("overrides") or {}), r["seed"]) for r in recs)


def test_a_killed_worker_s_group_is_planned_again_once(tmp_path, monkeypatch, local_ray):
    """A worker that dies on seed 2 of the first grid point is restarted; the group goes to a
    worker again and every (point, seed) is recorded exactly once, the loss reported once."""
    monkeypatch.setattr(engines, "_Worker", _stand_in(_once(str(tmp_path / "killed"), 2)))
    points = grid(CFG, ["contact.friction=0.5,0.45"])
    groups = task_groups(points, [0, 1, 2, 3], 1)
    recs: list[dict] = []
    lost: list[str] = []
    info = engines.run_ray(CFG, points, groups, 1, recs.append, workers=2, on_lost=lost.append)
    assert _keys(recs) == sorted((point_key(p), s) for p in points for s in [0, 1, 2, 3])
    assert info["lost"] == 1 and len(lost) == 1, lost
    assert "grid point 0 (contact.friction=0.5), seed 2 goes back" in lost[0], lost
    assert "try 2 of 3" in lost[0]
    # one process each, and a second for the worker lost if it was back before the end
    assert sorted(info["compiles"]) in ([1, 1], [1, 2]), info


def test_a_group_that_kills_every_worker_is_reported_not_retried(monkeypatch, local_ray):
    """Seed 3 kills whichever worker plans it: after 3 tries the sweep stops with a one-line
    error naming seed 3, and no record was passed on twice."""
    monkeypatch.setattr(engines, "_Worker", _stand_in(lambda seeds: 3 in seeds))
    points = grid(CFG, [])
    groups = task_groups(points, [0, 1, 2, 3, 4], 1)
    recs: list[dict] = []
    lost: list[str] = []
    with pytest.raises(JaxmanipError) as err:
        engines.run_ray(CFG, points, groups, 1, recs.append, workers=2, on_lost=lost.append)
    msg = str(err.value)
    assert msg.startswith("seed 3: its Ray worker was lost on each of 3 tries"), msg
    assert "\n" not in msg
    assert len(lost) == 2 and all("seed 3 goes back" in m for m in lost), lost
    assert len(_keys(recs)) == len(set(_keys(recs))) and 3 not in {r["seed"] for r in recs}


def test_every_worker_lost_for_good_is_an_error(monkeypatch, local_ray):
    """Without restarts (``RESTARTS = 0``), two workers lost on seed 0 leave nobody to plan:
    the sweep stops with one line saying so, not hanging."""
    monkeypatch.setattr(engines, "RESTARTS", 0)
    monkeypatch.setattr(engines, "_Worker", _stand_in(lambda seeds: 0 in seeds))
    points = grid(CFG, [])
    groups = task_groups(points, [0, 1, 2], 1)
    recs: list[dict] = []
    with pytest.raises(JaxmanipError, match="every Ray worker was lost") as err:
        engines.run_ray(CFG, points, groups, 1, recs.append, workers=2, on_lost=lambda m: None)
    assert "--resume continues" in str(err.value) and "\n" not in str(err.value)
    assert 0 not in {r["seed"] for r in recs}
