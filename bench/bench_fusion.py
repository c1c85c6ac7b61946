"""Costly values XLA:CPU recomputes inside fusions, in REACHABLE's compiled program (issue 24).

    python bench/bench_fusion.py --quick   # E = 1
    python bench/bench_fusion.py           # E = 1, 8, 64

XLA fuses elementwise producers into their consumers; when a consumer reads each element of a
producer several times (a broadcast: a joint's sine for each of the 9 entries of its rotation),
the producer is evaluated once per read. For cheap ops that is what fusion is for; for float64
transcendentals, which XLA:CPU evaluates element by element (sin / cos ~10 ns, atan2 ~20 ns,
rsqrt ~4 ns, against ~0.3 ns for an add), it multiplies their cost. Three of issue 24's levers
were such cases (the cone projection's rsqrt, forward kinematics' sin / cos, the ADMM block end).

For each fused computation of the optimized HLO (``reachable.lower(...).compile().as_text()``),
every costly op (sine, cosine, tan, atan2, rsqrt, exponential, log, power, erf, cbrt, and
divide / sqrt where the factor exceeds 4) whose fusion writes more elements than the op has:
the factor (fusion output / op elements, an upper bound on how often each value is recomputed;
a concatenate writes each operand's share only, so a factor of 2 on one is no recomputation) and
the op's source (its ``op_name``). Also counted: rsqrt ops at all (the float64 rsqrt is scalar).
Nothing is timed; the list is a pointer where to look in a profile.
"""

from __future__ import annotations

import re

import _harness as H

jax = H.setup_jax()

import numpy as np  # noqa: E402

from jaxmanip import load_model, params_from_config, reachable  # noqa: E402

COSTLY = ("sine", "cosine", "tan", "atan2", "rsqrt", "exponential", "log", "power", "erf", "cbrt")
CHEAPER = ("divide", "sqrt")  # vectorised on XLA:CPU: reported from a factor above 4 only
_OP = re.compile(
    r"%(\S+) = \w+\[([\d,]*)\]\S* (" + "|".join(COSTLY + CHEAPER) + r")\([^\n]*?"
    r"op_name=\"([^\"]*)\""
)
_ROOT = re.compile(r"ROOT %\S+ = \(?\w+\[([\d,]*)\]")


def _elements(shape: str) -> int:
    return int(np.prod([int(s) for s in shape.split(",") if s])) if shape else 1


def recomputed(hlo: str) -> list[dict]:
    """The costly ops fused into computations that write more elements than they have."""
    found = []
    for comp in re.split(r"\n(?=%|ENTRY)", hlo):
        head = comp.split("\n", 1)[0]
        if not head.startswith("%fused"):
            continue
        root = _ROOT.search(comp)
        if root is None:
            continue
        out = _elements(root.group(1))
        for m in _OP.finditer(comp):
            _, shape, op, op_name = m.groups()
            n = _elements(shape)
            factor = out / n
            if (op in COSTLY and factor > 1) or factor > 4:
                found.append(
                    dict(
                        fusion=head.split()[0].lstrip("%"),
                        op=op,
                        shape=shape,
                        factor=factor,
                        source=op_name.split("/")[-3:],
                    )  # fmt: skip
                )
    return found


def main(argv=None):
    ap = H.arguments(__doc__, quick="E = 1 only")
    ap.add_argument("--sizes", default=None, help="comma-separated E (default 1,8,64)")
    args = H.parse(ap, argv, render)
    mode = "quick" if args.quick else "full"
    sizes = (
        [int(e) for e in args.sizes.split(",")]
        if args.sizes
        else ([1] if args.quick else [1, 8, 64])
    )
    info = H.machine("float64")
    print(H.machine_line(info, mode), flush=True)
    cfg = H.paper_config()
    model = load_model(cfg)
    params = params_from_config(cfg, model)
    edges_all = H.bench_edges(cfg, model, max(sizes))
    rows = []
    for E in sizes:
        edges = H.edges_slice(edges_all, 0, E)
        hlo = H.compile_timed(reachable, model, params, edges).executable.as_text()
        found = recomputed(hlo)
        rsqrt = len(re.findall(r" rsqrt\(", hlo))
        rows.append(dict(E=E, found=found, rsqrt_ops=rsqrt))
        print(
            f"E={E}: {len(found)} costly ops recomputed in fusions, {rsqrt} rsqrt ops", flush=True
        )
    H.finish(info)
    out = dict(mode=mode, machine=info, rows=rows)
    H.publish("bench_fusion", out, render, write_md=not args.no_md)
    return out


def render(o) -> str:
    lines = [
        "### Costly values recomputed in fusions (`bench/bench_fusion.py`, issue 24)",
        "",
        H.machine_line(o["machine"], o["mode"]),
        "REACHABLE's optimized HLO, paper task edges; factor = elements the fusion writes / "
        "elements of the op (how often each value may be recomputed; 2 on a concatenate of "
        "two operands is none).",
        "",
    ]
    table = []
    for r in o["rows"]:
        seen = set()
        for f in r["found"]:
            key = (f["op"], f["shape"], round(f["factor"], 1), "/".join(f["source"]))
            if key in seen:
                continue
            seen.add(key)
            table.append([r["E"], f["op"], f["shape"], f"{f['factor']:.1f}", "/".join(f["source"])])
        if not r["found"]:
            table.append([r["E"], "-", "-", "-", "none"])
    lines.append(H.md_table(["E", "op", "op shape", "factor", "source (op_name, last 3)"], table))
    lines += ["", "rsqrt ops in the program: " + ", ".join(
        f"{r['rsqrt_ops']} at E = {r['E']}" for r in o["rows"]) + "."]  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    main()
