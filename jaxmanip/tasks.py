"""Deprecated name: the module is :mod:`jaxmanip.study.tasks` (issue 21: the periphery grouped
by job). ``import jaxmanip.tasks`` still gives that module, with a DeprecationWarning."""

import importlib
import sys
import warnings

warnings.warn(
    "jaxmanip.tasks is deprecated: import jaxmanip.study.tasks", DeprecationWarning, stacklevel=2
)
sys.modules[__name__] = importlib.import_module("jaxmanip.study.tasks")
