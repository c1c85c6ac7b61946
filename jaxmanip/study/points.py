"""Studies of many tasks: grids of config overrides x seeds (host only).

A study is a list of grid points, each a mapping of config overrides ``{"section.key": value}``
(the empty mapping: the config as it is), crossed with a list of seeds. Grid points come from
``--set KEY=V1,V2,...`` (the cartesian product of every ``--set``) and from ``--tasks
random:N[:SEED]`` (N random goals, :func:`jaxmanip.study.tasks.random_goals`, drawn from the config's
``[tasks]`` ranges), crossed with each other. Every point is resolved and validated before any
planning (a bad key or value is a ConfigError naming it). A (point, seed) pair is one task; its
sweep record carries the point's ``overrides`` and ``config_hash``, a hash of the resolved
configuration, and ``--resume`` skips the (point, seed) pairs already recorded.

Points that differ only in traced numbers (goal, friction, tolerances, search options, ...)
share one compiled planner (``Planner.set_task``); keys that fix compiled shapes
(:data:`jaxmanip.config.SHAPE_KEYS`) start a new planner for their points.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import tomllib
from collections.abc import Sequence

from ..config import Config
from ..errors import ConfigError, JaxmanipError


def _split_values(text: str) -> list[str]:
    """``"1,2,[0.1, 0.2]"`` -> ``["1", "2", "[0.1, 0.2]"]`` (commas inside brackets or quotes
    kept)."""
    out: list[str] = []
    cur: list[str] = []
    depth = 0
    quote: str | None = None
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = None
            continue
        if ch in "\"'":
            quote = ch
        elif ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _value(key: str, text: str):
    """One value as TOML reads it (``0.5``, ``true``, ``[0.1, 0, 0]``, ``"geodesic"``); a bare
    word is taken as a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if text and all(c.isalnum() or c in "_-." for c in text):
            return text
        raise JaxmanipError(f"--set {key}: cannot read the value {text!r}") from None


def parse_set(text: str) -> tuple[str, list]:
    """``"planner.goal_bias=0,0.2"`` -> ``("planner.goal_bias", [0, 0.2])``."""
    key, eq, values = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise JaxmanipError(f"--set {text!r}: expected SECTION.KEY=V1,V2,...")
    if "." not in key:
        raise JaxmanipError(f"--set {key}: expected SECTION.KEY")
    texts = _split_values(values)
    if any(not t for t in texts):
        raise JaxmanipError(f"--set {key}: empty value in {values!r}")
    return key, [_value(key, t) for t in texts]


def parse_tasks(text: str) -> tuple[int, int]:
    """``"random:N[:SEED]"`` -> ``(N, SEED)``."""
    parts = text.split(":")
    if parts[0] != "random" or len(parts) not in (2, 3):
        raise JaxmanipError(f"--tasks {text!r}: expected random:N or random:N:SEED")
    try:
        n = int(parts[1])
        seed = int(parts[2]) if len(parts) == 3 else 0
    except ValueError:
        raise JaxmanipError(f"--tasks {text!r}: N and SEED must be integers") from None
    if n < 1 or seed < 0:
        raise JaxmanipError(f"--tasks {text!r}: N must be >= 1 and SEED >= 0")
    return n, seed


def grid(cfg: Config, sets: Sequence[str] = (), tasks: str | None = None) -> list[dict]:
    """The study's grid points (override mappings; ``[{}]`` without ``--set`` or ``--tasks``),
    each validated against ``cfg`` (ConfigError naming the key)."""
    from .tasks import random_goals

    axes = []
    seen = set()
    for text in sets:
        key, vals = parse_set(text)
        if key in seen:
            raise JaxmanipError(f"--set {key} given twice")
        seen.add(key)
        axes.append([{key: _jsonable(v)} for v in vals])
    if tasks is not None:
        n, seed = parse_tasks(tasks)
        t = cfg.tasks
        goals = random_goals(n, seed, angle_deg=tuple(t.angle_deg), translation=t.translation)
        clash = seen & {f"task.{k}" for k in goals[0]}
        if clash:
            raise JaxmanipError(f"--set {sorted(clash)[0]} and --tasks both set the goal")
        axes.append([{f"task.{k}": _jsonable(v) for k, v in g.items()} for g in goals])
    points = [dict(kv for d in combo for kv in d.items()) for combo in itertools.product(*axes)]
    for p in points:
        resolve(cfg, p)  # refuse a bad key or value before any planning
    return points


def _jsonable(v):
    return (
        [float(x) if isinstance(x, (int, float)) else x for x in v]
        if isinstance(v, (list, tuple))
        else v
    )


def resolve(cfg: Config, overrides: dict) -> Config:
    """``cfg`` with a point's overrides, validated; the error names the key."""
    from .tasks import with_overrides

    if not overrides:
        return cfg
    for key in overrides:
        sec, _, name = key.partition(".")
        sections = {f.name for f in dataclasses.fields(cfg)} - {"path"}
        if sec not in sections:
            raise ConfigError(
                cfg.path, key, f"unknown section (expected one of {', '.join(sorted(sections))})"
            )
    return with_overrides(cfg, overrides)


def point_key(overrides: dict) -> str:
    """A grid point's identity in records and for ``--resume``: its overrides as canonical JSON."""
    return json.dumps(overrides, sort_keys=True)


def config_hash(cfg: Config) -> str:
    """A hash of the resolved configuration (16 hex digits): every value, with the hand's URDF
    by its content rather than its path (so a copy elsewhere, as on a Ray worker, hashes the
    same)."""
    from pathlib import Path

    data = cfg.to_dict()
    try:
        data["hand"]["urdf"] = hashlib.sha256(Path(cfg.hand.urdf).read_bytes()).hexdigest()
    except OSError:
        pass
    text = json.dumps(data, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def task_groups(points: list[dict], seeds: list[int], batch: int, done=frozenset()) -> list:
    """The study's work: ``(point index, [seeds])`` groups of at most ``batch`` seeds of one
    point (lockstep trees share a task), point-major, skipping the (point key, seed) pairs in
    ``done``."""
    out = []
    for i, p in enumerate(points):
        key = point_key(p)
        todo = [s for s in seeds if (key, s) not in done]
        for k in range(0, len(todo), batch):
            out.append((i, todo[k : k + batch]))
    return out


def point_runs(groups: list) -> list:
    """``(point index, [seeds])`` groups (:func:`task_groups`) joined into one run per grid
    point: consecutive groups of the same point in one list, in order (a planner's lockstep
    slots then take the point's next seed as soon as a tree finishes, instead of waiting
    for the slowest tree of each group)."""
    out: list = []
    for point, seeds in groups:
        if out and out[-1][0] == point:
            out[-1][1].extend(seeds)
        else:
            out.append((point, list(seeds)))
    return out


def format_points(points: list[dict], seeds: list[int], done: dict) -> str:
    """One line per grid point: its overrides, successes over seeds, median time."""
    import statistics

    lines = [f"{'successes':>10} {'median [s]':>10}  grid point"]
    for p in points:
        key = point_key(p)
        recs = [done[(key, s)] for s in seeds if (key, s) in done]
        ok = [r for r in recs if r["success"]]
        med = statistics.median(r["time_s"] for r in recs) if recs else float("nan")
        text = ", ".join(f"{k}={_short(v)}" for k, v in p.items()) or "(the config as it is)"
        lines.append(f"{len(ok):>4}/{len(recs):<5} {med:>10.2f}  {text}")
    return "\n".join(lines)


def _short(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.3g}" if isinstance(x, float) else str(x) for x in v) + "]"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


# --------------------------------------------------------------------------------------------
# The report of a study (jaxmanip report)
# --------------------------------------------------------------------------------------------


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a success rate k/n (95 % by default); (0, 1) when n = 0."""
    import math

    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, min(p, mid - half))  # exact at the ends (no rounding)
    hi = 1.0 if k == n else min(1.0, max(p, mid + half))
    return lo, hi


def _quantile(xs, q: float) -> float:
    import numpy as np

    return float(np.quantile(np.asarray(xs, float), q)) if xs else float("nan")


def reasons(rec: dict) -> dict:
    """A failed task's reasons: edges by first failing check, summed over stages and modes
    (``ok`` left out), and the stop reason under ``"stop: ..."``."""
    out: dict = {}
    d = rec.get("diagnosis") or {}
    for modes in (d.get("rejections") or {}).values():
        for hist in modes.values():
            for k, v in hist.items():
                if k != "ok":
                    out[k] = out.get(k, 0) + int(v)
    if not rec.get("success"):
        stop = f"stop: {rec.get('stop') or d.get('stop') or '?'}"
        out[stop] = out.get(stop, 0) + 1
    return out


def group_records(records: list[dict], by: str | None = None) -> list[tuple[str, list[dict]]]:
    """Records grouped per grid point (their ``overrides``), or by the value of one override
    key ``by`` (records without it are grouped under ``-``), in first-seen order."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        ov = r.get("overrides") or {}
        if by is None:
            key = ", ".join(f"{k}={_short(v)}" for k, v in ov.items()) or "(the config as it is)"
        else:
            key = f"{by}={_short(ov[by])}" if by in ov else f"{by}=-"
        groups.setdefault(key, []).append(r)
    return list(groups.items())


def summarise(records: list[dict], by: str | None = None) -> list[dict]:
    """Per group (:func:`group_records`): tasks, successes, the rate and its 95 % interval,
    median and p90 time [s], mean candidates, and the failures' reasons summed."""
    rows = []
    for key, rs in group_records(records, by):
        ok = [r for r in rs if r["success"]]
        lo, hi = wilson(len(ok), len(rs))
        why: dict = {}
        for r in rs:
            if not r["success"]:
                for k, v in reasons(r).items():
                    why[k] = why.get(k, 0) + v
        rows.append(
            {
                "group": key,
                "tasks": len(rs),
                "successes": len(ok),
                "rate": len(ok) / len(rs),
                "ci95": [lo, hi],
                "time_median_s": _quantile([r["time_s"] for r in rs], 0.5),
                "time_p90_s": _quantile([r["time_s"] for r in rs], 0.9),
                "candidates_mean": sum(r["candidates"] for r in rs) / len(rs),
                "reasons": dict(sorted(why.items(), key=lambda kv: -kv[1])),
            }
        )
    return rows


def format_summary(rows: list[dict]) -> str:
    lines = [
        f"{'success':>9} {'rate [95% CI]':>20} {'median':>8} {'p90':>8} {'X_rand':>7}  group; top reasons of the failures"
    ]
    for r in rows:
        lo, hi = r["ci95"]
        top = ", ".join(f"{k} {v}" for k, v in list(r["reasons"].items())[:3])
        lines.append(
            f"{r['successes']:>4}/{r['tasks']:<4} {100 * r['rate']:>5.0f} % [{100 * lo:3.0f}, {100 * hi:3.0f}] % "
            f"{r['time_median_s']:>7.2f}s {r['time_p90_s']:>7.2f}s {r['candidates_mean']:>7.1f}  "
            f"{r['group']}" + (f"; {top}" if top else "")
        )
    return "\n".join(lines)


def read_study(path) -> list[dict]:
    """Every record of a results file (JSON lines; a partial last line, from an interrupted
    write, ignored), as a list; JaxmanipError for a missing file or a bad line."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise JaxmanipError(f"{p}: results file not found")
    lines = p.read_text(encoding="utf-8").split("\n")
    out = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict) or "seed" not in rec or "success" not in rec:
                raise ValueError
        except ValueError:
            if i == len(lines) - 1:
                break
            raise JaxmanipError(f"{p}: line {i + 1} is not a sweep record") from None
        out.append(rec)
    if not out:
        raise JaxmanipError(f"{p}: no sweep records")
    return out
