"""Deprecated name: the module is :mod:`jaxmanip.io.planfile` (issue 21: the periphery grouped
by job). ``import jaxmanip.planfile`` still gives that module, with a DeprecationWarning."""

import importlib
import sys
import warnings

warnings.warn(
    "jaxmanip.planfile is deprecated: import jaxmanip.io.planfile", DeprecationWarning, stacklevel=2
)
sys.modules[__name__] = importlib.import_module("jaxmanip.io.planfile")
