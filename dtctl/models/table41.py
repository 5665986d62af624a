"""Moved to :mod:`dtctl.studies.table41` (a study that runs the engine); re-exported here for old imports."""

from dtctl.studies.table41 import *  # noqa: F401,F403
from dtctl.studies.table41 import __all__  # noqa: F401
