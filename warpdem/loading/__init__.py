"""Uniaxial tension and compression tests on built specimens (docs/spec.md §7, §9): protocols and
measurement (:mod:`.protocol`), the checkpointed run (:mod:`.run`), figures and the USD stage
(:mod:`.report`)."""

from .protocol import (
    FAST_SETTING,
    LOADING_TIMESTEP,
    LoadingOptions,
    PlatenGauge,
    cross_section,
    loading_solver_options,
    platen_bodies,
    prepare_specimen,
)
from .run import LoadingRun, read_frame, read_results

__all__ = [
    "FAST_SETTING",
    "LOADING_TIMESTEP",
    "LoadingOptions",
    "LoadingRun",
    "PlatenGauge",
    "cross_section",
    "loading_solver_options",
    "platen_bodies",
    "prepare_specimen",
    "read_frame",
    "read_results",
]
