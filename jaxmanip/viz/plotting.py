"""What every PNG of the package shares (matplotlib, Agg, imported when drawing): the matplotlib
check, figure sizes and their rc settings, atomic PNG writes, the per-edge line plot, the edges'
time spans, the finger legend and equal 3-D axes. The figures themselves: :mod:`.figures`
(tree, Gauss map, time series), :mod:`.hand_figure` (hand snapshots), :mod:`.replay_figures`
(a replay)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import JaxmanipError
from ..io.files import atomic_path
from .views import DEFAULT_SIZE, finger_color

# a legend to the right of its axes, its top at theirs
SIDE_LEGEND = dict(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="x-small", frameon=False)
MM = 1000.0  # m -> mm


def require_matplotlib():
    """The matplotlib module, or a JaxmanipError saying how to install it."""
    try:
        import matplotlib
    except ImportError:
        raise JaxmanipError(
            "figures need matplotlib: pip install 'jaxmanip[viz]' (or matplotlib)"
        ) from None
    return matplotlib


def figure_size(size) -> tuple[int, int]:
    """``(width, height)`` in pixels as ints; JaxmanipError unless both are positive."""
    w, h = (int(v) for v in size)
    if w < 1 or h < 1:
        raise JaxmanipError(f"figure size must be positive, got {w}x{h}")
    return w, h


def parse_size(text: str) -> tuple[int, int]:
    """'1200x900' -> (1200, 900); :class:`JaxmanipError` on anything else."""
    import re

    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*(?:px)?\s*", text or "")
    if not m:
        raise JaxmanipError(
            f"--size: expected WIDTHxHEIGHT in pixels (e.g. 1200x900), got {text!r}"
        )
    w, h = int(m.group(1)), int(m.group(2))
    if not (200 <= w <= 10000 and 200 <= h <= 10000):
        raise JaxmanipError(f"--size: width and height must be within 200..10000 px, got {w}x{h}")
    return w, h


def figure_rc(size, dpi: int) -> tuple[dict, tuple[int, int]]:
    """``(rc, (w, h))``: matplotlib rc settings whose fonts scale with the figure's size against
    :data:`DEFAULT_SIZE`, and the size checked (:func:`figure_size`)."""
    w, h = figure_size(size)
    scale = min(w / DEFAULT_SIZE[0], h / DEFAULT_SIZE[1])
    rc = {"font.size": max(5.0, 10.0 * scale), "axes.titlesize": "medium", "savefig.dpi": dpi}
    return rc, (w, h)


def new_figure(size, dpi):
    from matplotlib.figure import Figure

    w, h = size
    return Figure(figsize=(w / dpi, h / dpi), dpi=dpi)


def save_png(fig, path: Path, dpi: int) -> None:
    """Write ``fig`` to ``path`` atomically (a temporary file beside it, then a rename)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")


def plot_per_edge(ax, t, edge, y, **kw) -> None:
    """``y`` over ``t``, each edge's samples on their own line, so that the jumps at the nodes
    are not joined by a slanted line; the first edge's line carries ``kw``'s label."""
    for n, e in enumerate(np.unique(edge)):
        idx = edge == e
        ax.plot(t[idx], y[idx], **(kw if n == 0 else {**kw, "label": None}))


def edge_spans(t, edge, E: int) -> dict[int, tuple[float, float]]:
    """Edge -> (``t`` at its first sample, at its last), for the edges ``0 .. E - 1`` that have
    samples (``edge (K,)`` the edge of each sample), in edge order."""
    spans = {}
    for e in range(E):
        idx = np.nonzero(edge == e)[0]
        if len(idx):
            spans[e] = (float(t[idx[0]]), float(t[idx[-1]]))
    return spans


def finger_handles(F: int, lw: float) -> list:
    """Legend lines ``finger 1 .. F`` in the finger colours."""
    from matplotlib.lines import Line2D

    return [Line2D([], [], color=finger_color(i), lw=lw, label=f"finger {i + 1}") for i in range(F)]


def equal_3d(ax, pts: np.ndarray, pad: float = 0.05) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2, 1e-9) * (1 + pad)
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
