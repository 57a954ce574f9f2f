"""The frozen feature set that kernels are specialised on ("a scene pays only for what it uses")."""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class Features:
    """Which optional physics a scene and solver use; each combination compiles its own kernels.

    Attributes:
        clumps: some body has more than one particle (rigid clumps), so particle and body indices differ
            and forces on pebbles reduce onto their body with a lever arm.
        bonds: the model has a bond list (modified parallel bonds, kernels/bonds.py).
        walls: the scene has planar or cylindrical walls.
        moving_walls: some wall has a non-zero prescribed velocity.
        kinematic: some body moves at a prescribed velocity (platens, fixed bodies).
        damping: local non-viscous damping (Eq. 34-35) is on.
        track_energy: accumulate kinetic and potential energy every step (diagnostics, tests).
        deterministic: sum contact forces in a fixed order (per-pair storage and per-body gather) instead
            of atomics, so that runs are bit-identical on CUDA too.
    """

    clumps: bool = False
    bonds: bool = False
    walls: bool = False
    moving_walls: bool = False
    kinematic: bool = False
    damping: bool = True
    track_energy: bool = False
    deterministic: bool = False

    @property
    def spread_sums(self) -> bool:
        """Atomic sums onto crowded bodies (clumps of many pebbles, platens) go to SPREAD_WAYS partial
        sums per body, folded in at integration (kernels/geometry.py). Not in deterministic mode, which
        gathers in a fixed order instead; derived, so it adds no kernel variant."""
        return self.clumps and not self.deterministic

    @property
    def key(self) -> str:
        """A short, stable name for the Warp module of this feature set (e.g. ``"c1w0m0k1d1e0x0"``)."""
        letters = {
            "clumps": "c",
            "bonds": "b",
            "walls": "w",
            "moving_walls": "m",
            "kinematic": "k",
            "damping": "d",
            "track_energy": "e",
            "deterministic": "x",
        }
        return "".join(f"{letters[f.name]}{int(getattr(self, f.name))}" for f in fields(self))
