"""Reproduction studies: analyses of published tables that run the closed-loop engine.

:mod:`dtctl.studies.table41` reproduces thesis Table 4.1 (the m = 1 design on
plants with 1-3 modes; ``docs/table4.1.md``).  Studies import the engine, so
they live outside :mod:`dtctl.models` (case builders from physical data),
which stays free of simulation imports.
"""
