"""``python -m jaxmanip.cli``: the command line (:func:`jaxmanip.cli.main`)."""

import sys

from . import main

sys.exit(main())
