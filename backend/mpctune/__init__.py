"""mpctune: tuning model predictive controllers from expert bandit feedback."""

from mpctune.errors import MpctuneError

__version__ = "0.1.0"
__all__ = ["MpctuneError", "__version__"]
