"""Deprecated name: the module is :mod:`jaxmanip.study.report` (issue 21: the periphery grouped
by job). ``import jaxmanip.report`` still gives that module, with a DeprecationWarning."""

import importlib
import sys
import warnings

warnings.warn(
    "jaxmanip.report is deprecated: import jaxmanip.study.report", DeprecationWarning, stacklevel=2
)
sys.modules[__name__] = importlib.import_module("jaxmanip.study.report")
