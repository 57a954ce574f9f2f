"""How a Solver's parts are made for a model, and how they follow the model's changes after that.

A Model changes after creation only through ``Model.assign``, ``Model.set_bonds`` and ``Model.changed``,
each of which bumps ``Model.revision`` and names the part that changed (warpdem/model.py). The Solver
asks its :class:`ModelWatch` once per block (and in prepare()) what changed since it last looked, and
:func:`refresh` does per part:

* any change: the kernel structs are bound again and captured graphs dropped (a graph replays the
  struct contents and by-value arguments it was captured with);
* masses: the health check reads the free mass and the kinematic bodies again; the automatic step is
  estimated again before the next block;
* stiffness: the automatic step is estimated again before the next block;
* friction, walls, geometry: nothing more (the kernels read those arrays in place);
* bonds, or a changed feature set (a wall velocity made non-zero): every part is made again
  (:func:`compose`: kernels, per-bond buffers, the event buffer), with what the run has accumulated
  carried over (:func:`carry_over`), and the state is prepared again (its bond arrays, the neighbour
  list's bonded pairs).
"""

from __future__ import annotations

import dataclasses

import warp as wp

from ..model import Model
from ..validation import ValidationError
from .bindings import Absent, Binder, BodySums
from .blocks import BlockRunner, GraphSupport
from .forces import ForcePipeline
from .health import HealthCheck
from .integrator import Integrator
from .neighbours import NeighbourList
from .options import SolverOptions
from .recovery import Recovery
from .timestep import TimestepEstimator


@dataclasses.dataclass
class Parts:
    """The parts a Solver composes, made for one feature set and bond list."""

    features: object
    binder: Binder
    neighbours: NeighbourList
    forces: ForcePipeline
    integrator: Integrator
    timestep: TimestepEstimator
    health: HealthCheck
    blocks: BlockRunner
    recovery: Recovery


def compose(model: Model, options: SolverOptions, graph_support: GraphSupport) -> Parts:
    """Make every part for ``model`` as it is now."""
    if options.escape_radius is not None and any(float(g) != 0.0 for g in model.gravity[:2]):
        # A particle escaping under lateral gravity could curve back: only axial gravity keeps it away.
        raise ValidationError(
            f"escape_radius = {options.escape_radius} m needs gravity along z only; the model's is "
            f"{tuple(float(g) for g in model.gravity)} m/s^2"
        )
    features = dataclasses.replace(
        model.features,
        damping=options.damping > 0.0,
        track_energy=options.track_energy,
        deterministic=bool(options.deterministic),
    )
    absent = Absent(model.device)
    sums = BodySums(model, features)
    binder = Binder(model, features, sums)
    neighbours = NeighbourList(model, features, binder, absent, options.skin, options.escape_radius)
    forces = ForcePipeline(model, features, neighbours, absent)
    integrator = Integrator(model, features, options.damping, sums, neighbours, forces.energy)
    timestep = TimestepEstimator(
        model, options.safety, options.dt_max, binder, forces, integrator, options.damping
    )
    health = HealthCheck(model, features, options.ke_jump_factor, integrator)
    blocks = BlockRunner(
        model, binder, neighbours, forces, integrator, timestep, health,
        True if options.use_graph is None else bool(options.use_graph), graph_support,
    )  # fmt: skip
    limit = 0 if options.dt is not None else options.recover
    recovery = Recovery(limit, blocks, health, timestep, forces.events if features.bonds else None)
    return Parts(features, binder, neighbours, forces, integrator, timestep, health, blocks, recovery)


def carry_over(old: Parts, new: Parts) -> None:
    """Give the parts made again what the run accumulated in the old ones: rebuild count, block
    statistics and graph mode, crack events, the kinetic-energy reference, the recoveries with their
    halved safety factor, the omega_max estimator with its last estimate and mode."""
    wp.copy(new.neighbours.rebuild_counter, old.neighbours.rebuild_counter)
    new.blocks.stats = dict(old.blocks.stats)
    new.blocks.use_graph = old.blocks.use_graph
    new.blocks.rebuild_in_graph = old.blocks.rebuild_in_graph
    new.blocks.graph_error = old.blocks.graph_error
    new.forces.events.adopt_history(old.forces.events)
    new.health.kinetic_previous = old.health.kinetic_previous
    new.timestep.safety = old.timestep.safety
    new.timestep.spectrum = old.timestep.spectrum  # its last estimate and mode (the warm start)
    new.recovery.records = old.recovery.records


class ModelWatch:
    """The model revision a Solver's parts are up to date with."""

    def __init__(self, model: Model):
        self.model = model
        self.revision = model.revision
        self.features = model.features

    @property
    def stale(self) -> bool:
        """Whether the model changed since the last :meth:`changes`."""
        return self.model.revision != self.revision

    def changes(self) -> frozenset:
        """The parts changed since the last call (empty if none); a changed feature set counts as
        ``"bonds"`` (every part is made again for it)."""
        model = self.model
        if model.revision == self.revision:
            return frozenset()
        parts = model.changes_since(self.revision)
        if model.features != self.features:
            parts = parts | {"bonds"}
        self.revision, self.features = model.revision, model.features
        return parts


def refresh(parts: Parts, changed: frozenset) -> bool:
    """Bring ``parts`` up to date with the ``changed`` model parts short of making them again (see the
    module docstring); True if the automatic step must be estimated again."""
    parts.binder.forget()
    parts.blocks.forget_graphs()
    if "masses" in changed:
        parts.health.read_bodies()
    return bool(changed & {"masses", "stiffness"})


def check_bond_arrays(model: Model, state) -> None:
    """Give ``state`` bond arrays if the model has bonds and it has none; refuse arrays of another
    bond list (a state bonded separately would step with other bonds' status)."""
    if model.bonds is None:
        return
    if not hasattr(state, "bond_status"):
        state.add_bond_arrays()
    elif state.bond_status.shape[0] != model.bonds.count:
        raise ValueError(
            f"state: its bond arrays hold {state.bond_status.shape[0]} bonds, the model has "
            f"{model.bonds.count}; allowed: a state bonded with the model's bond list (model.state(), or "
            "the state passed to install_bonds / add_bonds)"
        )
