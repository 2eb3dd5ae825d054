"""``dispbench.testing``: the testing kit for methods (``check_method``); see
``dispbench.harness.testing``."""

from .harness.testing import *  # noqa: F403 (the kit's public names)
from .harness.testing import __all__  # noqa: F401
