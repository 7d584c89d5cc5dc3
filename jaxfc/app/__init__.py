"""The command line (``jaxfc run | mc | report | tune``)."""

from ._cli import DEFAULT_CONFIG as DEFAULT_CONFIG
from ._cli import DEFAULT_STUDY as DEFAULT_STUDY
from ._cli import DEFAULT_TUNING as DEFAULT_TUNING
from ._cli import main as main
