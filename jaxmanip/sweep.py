"""Deprecated name: the module is :mod:`jaxmanip.study.sweep` (issue 21: the periphery grouped
by job). ``import jaxmanip.sweep`` still gives that module, with a DeprecationWarning."""

import importlib
import sys
import warnings

warnings.warn(
    "jaxmanip.sweep is deprecated: import jaxmanip.study.sweep", DeprecationWarning, stacklevel=2
)
sys.modules[__name__] = importlib.import_module("jaxmanip.study.sweep")
