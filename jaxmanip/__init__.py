"""jaxmanip: randomized manipulation planning with contact-mode switching (Yashima 2004), in JAX.

The public API; see DESIGN.md for the architecture: config -> model -> kernels -> reachable ->
tree -> plan file -> viz/CLI.
"""

from .config import Config as Config
from .config import load_config as load_config
from .config import load_model as load_model
from .errors import ConfigError as ConfigError
from .errors import JaxmanipError as JaxmanipError
from .hand import HandModel as HandModel
from .hand import load_hand as load_hand

__version__ = "0.1.0"
