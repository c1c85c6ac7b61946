"""Studies: sweeps of the planner over seeds and grid points, and what is read from them.

- :mod:`jaxmanip.study.points`: grid points (``--set``, ``--tasks``), task groups, the records'
  summaries (success rates with Wilson intervals, rejection reasons), ``read_study``;
- :mod:`jaxmanip.study.sweep`: planning the tasks in this process or in worker processes,
  records and resuming (``jaxmanip sweep``);
- :mod:`jaxmanip.study.engines`: the same on a Ray cluster (the ``cluster`` extra);
- :mod:`jaxmanip.study.tasks`: random goals for the studies' tasks;
- :mod:`jaxmanip.study.report`: tables of records beside the paper's Table II.

Host-side. docs/studies.md describes how a study runs.
"""
