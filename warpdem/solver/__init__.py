"""The solver: :class:`Solver` composes a neighbour list, a force pipeline, an integrator, a timestep
estimator, a block runner and health checks (one module each in this package; docs/design.md)."""

from .bindings import SPREAD_MIN_PARTICLES, Bindings
from .blocks import DEFAULT_GRAPH_SUPPORT, GraphSupport
from .facade import Solver
from .options import DT_ROUND_BITS, MOTION_ROUNDING_TOLERANCE, SimulationError, SolverOptions

__all__ = [
    "DEFAULT_GRAPH_SUPPORT",
    "DT_ROUND_BITS",
    "MOTION_ROUNDING_TOLERANCE",
    "SPREAD_MIN_PARTICLES",
    "Bindings",
    "GraphSupport",
    "SimulationError",
    "Solver",
    "SolverOptions",
]
