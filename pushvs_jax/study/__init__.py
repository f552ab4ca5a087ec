"""Experiment study tools: the typed experiment configuration (``config``)."""

from .config import *  # noqa: F401,F403
from .config import __all__  # noqa: F401
