"""The visual record of plans, replays and studies: rerun recordings and static figures.
Host-only code for finished results; nothing here is traced. ``rerun``, ``matplotlib`` and JAX
are imported inside the functions that use them, so importing this package costs none of them.

Three views of a plan, as in the paper's figures, from a :class:`~jaxmanip.io.plan.Plan` (or
what :func:`~jaxmanip.io.planfile.as_plan` takes): the explored tree over object positions
(Fig. 8, the rejected candidates coloured by the reason of their most advanced mode), the
orientation Gauss map (Fig. 9) and the hand and the object along the plan (Fig. 10), with time
series of torques, forces and modes. What each view shows and why: docs/views.md.

The modules, data flowing down (views -> the drawing modules):

=========================  =====================================================================
``views.py``               plan -> what is drawn: :func:`tree_view` (:class:`TreeView`, the
                           rejected candidates and the reason shown), :func:`hand_track`
                           (:class:`HandTrack`, the hand's boxes and plates at every sample), the
                           colours, the summary lines
``recording.py``           :func:`record_plan`, the rerun recording of a plan (``jaxmanip show``;
                           its entity-path table is there), and the recording stream all use
``plotting.py``            what every PNG shares: the matplotlib check, sizes, atomic writes
``figures.py``             :func:`write_figures`, the plan's PNGs (``jaxmanip figures``): tree,
                           Gauss map, time series, and the hand's from ``hand_figure.py``
``hand_figure.py``         ``hand.png``: snapshots of the hand and the object (Fig. 10)
``replay_recording.py``    :func:`record_replay`, the rerun recording of a MuJoCo replay
                           (:mod:`jaxmanip.sim`) over its plan (entities listed there)
``replay_figures.py``      :func:`replay_figure`, the replay's PNG from its report
``study.py``               a sweep's study (``jaxmanip report --out``): :func:`write_study_figures`
                           (capability map, times, reasons) and :func:`record_study`
=========================  =====================================================================
"""

from __future__ import annotations

from ..io.planfile import as_plan
from .figures import write_figures
from .plotting import figure_size, parse_size, require_matplotlib
from .recording import ViewerUnavailable, record_plan
from .replay_figures import replay_figure
from .replay_recording import record_replay, replay_frames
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
