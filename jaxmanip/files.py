"""Deprecated name: the module is :mod:`jaxmanip.io.files` (issue 21: the periphery grouped
by job). ``import jaxmanip.files`` still gives that module, with a DeprecationWarning."""

import importlib
import sys
import warnings

warnings.warn(
    "jaxmanip.files is deprecated: import jaxmanip.io.files", DeprecationWarning, stacklevel=2
)
sys.modules[__name__] = importlib.import_module("jaxmanip.io.files")
