"""Every enumeration of warpdem, in one pure-Python module (no Warp): the host code uses the enums,
and the kernels' ``wp.constant`` values are derived from them (kernels/laws.py, kernels/bonds.py), so
the two cannot drift apart. Re-exported where users meet them (``warpdem.Phase``, ``warpdem.WallKind``,
``warpdem.ContactClass``).
"""

from enum import IntEnum, IntFlag


class Phase(IntEnum):
    """What a particle is made of; decides its colour in outputs and, with bonds, the contact class."""

    MORTAR = 0
    FINE_AGGREGATE = 1
    AGGREGATE = 2
    PLATEN = 3
    OTHER = 4


class WallKind(IntEnum):
    """Wall geometry: an infinite plane, or the inside of an infinite cylinder surface."""

    PLANE = 0
    CYLINDER = 1


class BodyFlag(IntFlag):
    """Bits of ``Model.body_flags``."""

    KINEMATIC = 1  #: moves at its prescribed velocity; forces on it are only recorded
    CLUMP = 2  #: a rigid clump of several pebbles (anisotropic inertia, orientation tracked)


class ContactClass(IntEnum):
    """Class of a contact (docs/spec.md §1): sets the stiffness and strength factors of its bond."""

    MORTAR = 0  #: mortar-mortar (non-ITZ); the only class with a residual state after tension
    ITZ = 1  #: aggregate-mortar or aggregate-aggregate (interfacial transition zone)
    WALL = 2  #: platen (ball-wall) - specimen


class BondStatus(IntEnum):
    """State of a bond (``State.bond_status``, docs/spec.md §4)."""

    INTACT = 0
    RESIDUAL = 1  #: failed in tension, still carrying the softening residual (mortar only)
    BROKEN = 2  #: gone: the pair is a linear contact again


class FailureMode(IntEnum):
    """How a bond failed (crack events' ``mode``)."""

    TENSION = 0
    COMPRESSION = 1
    SHEAR = 2
