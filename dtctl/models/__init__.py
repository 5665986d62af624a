"""Model builders: case files computed from physical data.

:mod:`dtctl.models.flexlink` builds the single-link flexible manipulator of
thesis section 4.2 / Appendix C with any number of assumed modes.
"""

from dtctl.models.flexlink import (
    FlexlinkModel,
    FlexlinkParameters,
    ModeShape,
    assemble,
    flexlink_case,
    flexlink_case_yaml,
    mode_shapes,
)

__all__ = [
    "FlexlinkModel",
    "FlexlinkParameters",
    "ModeShape",
    "assemble",
    "flexlink_case",
    "flexlink_case_yaml",
    "mode_shapes",
]
