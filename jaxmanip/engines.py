"""Deprecated name: the module is :mod:`jaxmanip.study.engines` (issue 21: the periphery grouped
by job). ``import jaxmanip.engines`` still gives that module, with a DeprecationWarning."""

import importlib
import sys
import warnings

warnings.warn(
    "jaxmanip.engines is deprecated: import jaxmanip.study.engines",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = importlib.import_module("jaxmanip.study.engines")
