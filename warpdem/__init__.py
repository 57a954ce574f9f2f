"""warpdem: discrete-element simulation of concrete fracture on NVIDIA Warp (CPU and CUDA).

The main entry points::

    from warpdem import ModelBuilder, Solver, Material
    builder = ModelBuilder(gravity=(0, 0, -9.81)); ...; model = builder.finalize("cuda")
    state = model.state(); Solver(model).advance(state, 1000)

See README.md and docs/ for the physics, the verification cases and the benchmarks.
"""

__version__ = "0.1.0"

from .bond_params import BOND_CA, BOND_CB, BondModel, ContactClass  # noqa: E402
from .bonds import Bonds, install_bonds  # noqa: E402
from .builder import ModelBuilder  # noqa: E402
from .materials import AGGREGATE_BASALT, MORTAR_CA, MORTAR_CB, Material  # noqa: E402
from .model import Model, Phase, State, WallKind  # noqa: E402
from .solver import SimulationError, Solver, SolverOptions  # noqa: E402

__all__ = [
    "AGGREGATE_BASALT",
    "BOND_CA",
    "BOND_CB",
    "BondModel",
    "Bonds",
    "ContactClass",
    "install_bonds",
    "MORTAR_CA",
    "MORTAR_CB",
    "Material",
    "Model",
    "ModelBuilder",
    "Phase",
    "SimulationError",
    "Solver",
    "SolverOptions",
    "State",
    "WallKind",
    "__version__",
]
