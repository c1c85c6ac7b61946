"""The visual record of plans, replays and studies (DESIGN section 6): rerun recordings and
static figures. Host-only code for finished results; nothing here is traced. ``rerun``,
``matplotlib`` and JAX are imported inside the functions that use them, so importing this
package costs none of them.

Three views of a plan, as in the paper's figures, from a plan file (or its arrays,
:func:`~jaxmanip.io.planfile.read_plan`):

* the explored tree over object positions (Fig. 8): every tree node labelled ``"k MODE"`` (``k``
  the order in which it was added, node 0 the initial pose; ``MODE`` the contact mode of the edge
  into it), tree edges, the solution path to the goal, and the rejected candidates coloured by
  the reason REACHABLE gave. A candidate fails in every mode, each for its own reason; the one
  shown is that of the *most advanced* mode, the mode whose trajectory got furthest (largest
  ``first_fail`` step) before it failed, ties going to the first mode in the planner's order
  (RRR first). Plans without ``meta["tree"]`` show the solution path only.
* the orientation Gauss map (Fig. 9): the three principal axes of every node's rotation (the
  columns of ``R``, object axes in the palm frame) as points on the unit sphere, x red, y green,
  z blue; the path's axes traced over the plan's samples and its nodes highlighted.
* the hand and the object along the plan (Fig. 10): links (the URDF's visual boxes), plates (the
  collision boxes), the ellipsoid, contact points coloured by mode (rolling blue, sliding orange)
  and the finger forces on the object as arrows ending at the contact point; time series of the
  joint torques, normal forces and per-finger modes.

The rooms, data flowing down (views -> the drawing modules):

=================  ===========================================================================
``views.py``       plan -> what is drawn: :func:`tree_view` (:class:`TreeView`, the rejected
                   candidates and the reason shown), :func:`hand_track` (:class:`HandTrack`, the
                   hand's boxes and plates at every sample), the colours, the summary lines
``recording.py``   :func:`record_plan`, the rerun recording of a plan (``jaxmanip show``; its
                   entity-path table is there), and the atomic recording stream all use
``figures.py``     :func:`write_figures`, the plan's PNGs (``jaxmanip figures``): tree, Gauss
                   map, hand snapshots, time series; the matplotlib check and sizes
``replay.py``      a MuJoCo replay (:mod:`jaxmanip.sim`) over its plan: :func:`record_replay`
                   (application ``jaxmanip-replay``, entities ``world/sim/*``, ``world/plan/*``,
                   ``plots/*``, listed there) and :func:`replay_figure` (one PNG)
``study.py``       a sweep's study (``jaxmanip report --out``): :func:`write_study_figures`
                   (capability map, times, reasons) and :func:`record_study`
=================  ===========================================================================
"""

from __future__ import annotations

from ..io.planfile import as_plan
from .figures import figure_size, parse_size, require_matplotlib, write_figures
from .recording import ViewerUnavailable, record_plan
from .replay import record_replay, replay_figure, replay_frames
from .study import capability, record_study, task_goal, write_study_figures
from .views import (
    DEFAULT_DPI,
    DEFAULT_SIZE,
    MAX_SNAPSHOTS,
    HandTrack,
    Rejected,
    TreeView,
    hand_track,
    quat_xyzw,
    rot_from_wxyz,
    shown_reason,
    snapshot_nodes,
    tree_view,
)

__all__ = [
    "DEFAULT_DPI",
    "DEFAULT_SIZE",
    "MAX_SNAPSHOTS",
    "HandTrack",
    "Rejected",
    "TreeView",
    "ViewerUnavailable",
    "as_plan",
    "capability",
    "figure_size",
    "hand_track",
    "parse_size",
    "quat_xyzw",
    "record_plan",
    "record_replay",
    "record_study",
    "replay_figure",
    "replay_frames",
    "require_matplotlib",
    "rot_from_wxyz",
    "shown_reason",
    "snapshot_nodes",
    "task_goal",
    "tree_view",
    "write_figures",
    "write_study_figures",
]
