"""The frozen feature set that kernels are specialised on ("a scene pays only for what it uses")."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, fields

#: One letter per flag, for module names.
_LETTERS = {
    "clumps": "c",
    "bonds": "b",
    "walls": "w",
    "moving_walls": "m",
    "kinematic": "k",
    "damping": "d",
    "track_energy": "e",
    "deterministic": "x",
}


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
        return "".join(f"{_LETTERS[f.name]}{int(getattr(self, f.name))}" for f in fields(self))


def specialised(stage: str, *flags: str) -> Callable:
    """Decorator of a kernel factory ``build(features, module)`` of one stage (bodies, contacts, ...):
    ``make(features)`` builds the stage once per combination of the ``flags`` it uses, in a Warp module
    named after them (``warpdem_<stage>_<letters>``, e.g. ``warpdem_grid_c1b0``), and returns the same
    namespace for feature sets that differ only in flags the stage does not read. The other flags are
    False in the features the factory sees, so it cannot read them by mistake. Fewer variants: less
    compile time, and no module defined twice.
    """
    names = [f.name for f in fields(Features)]
    unknown = set(flags) - set(names)
    if unknown:
        raise ValueError(f"specialised({stage!r}): unknown feature flags {sorted(unknown)}; allowed: {names}")
    used = [name for name in names if name in flags]  # in field order: stable module names

    def decorate(build: Callable) -> Callable:
        @functools.cache
        def cached(values: tuple):
            chosen = dict(zip(used, values, strict=True))
            features = Features(**({name: False for name in names} | chosen))
            letters = "".join(f"{_LETTERS[name]}{int(value)}" for name, value in chosen.items())
            return build(features, f"warpdem_{stage}_{letters}")

        @functools.wraps(build)
        def make(features: Features):
            return cached(tuple(bool(getattr(features, name)) for name in used))

        return make

    return decorate
