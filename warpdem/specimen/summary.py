"""The summary of a specimen build: the dict that :func:`~warpdem.specimen.build.build_specimen` returns
in ``SpecimenResult.summary`` and ``warpdem specimen`` writes as JSON beside the specimen file.

Its keys are read by the loading reports, the ensembles and docs/results; :data:`SUMMARY_KEYS` are the
ones every summary has first (the command line's), the rest are diagnostics (docs/specimen.md, stage 7,
"Summary counts").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..bond_params import BondModel
from ..model import Model, Phase, State
from .bodies import Bodies, Templates
from .gradation import Cylinder
from .profile import AxialProfile, axial_profile

__all__ = ["BondNetwork", "FinalModel", "SUMMARY_KEYS", "overlapping_pairs", "summarize"]

#: Keys of the summary dict (the issue's CLI JSON).
SUMMARY_KEYS = (
    "particles",
    "clumps",
    "pebbles",
    "fine_aggregates",
    "mortar",
    "platen_pebbles",
    "bonds",
    "contacts_per_particle",
    "height_mm",
    "diameter_mm",
    "volume_fraction_percent",
    "max_overlap_mm",
    "generation_seconds",
    "device",
    "seed",
)


@dataclass(frozen=True)
class FinalModel:
    """The final model's stage result: ``model`` and ``state`` (real materials, no gravity, platens),
    ``platens`` (builder indices (bottom, top) or None), ``platen_pebbles`` (their particle count) and
    ``platen_distance`` [m], the height of the top platen's face (the lid's, or the packing's top without
    a lid)."""

    model: Model
    state: State
    platens: tuple[int, int] | None
    platen_pebbles: int
    platen_distance: float


@dataclass(frozen=True)
class BondNetwork:
    """The bonding stage's result: the candidate ``pairs`` (gap <= the bond gap, platen pairs included)
    and ``touching`` ones (gap <= the BondModel's own 1e-8 m), which of the pairs involve a platen, each
    pair's overlap [m] (negative: a gap), the installed ``bond_model`` (its tolerance the bond gap), the
    bond count and classes (0 and {} without bonds)."""

    pairs: np.ndarray
    touching: np.ndarray
    platen_pair: np.ndarray
    overlap: np.ndarray
    bond_model: BondModel
    bonds: int
    bond_classes: dict


def summarize(options, setup, templates: Templates, bodies: Bodies, final: FinalModel, network: BondNetwork,
              *, pressed, compaction, expansion: float, stage_seconds: dict, started: float):  # fmt: skip
    """The summary dict and the axial profile (None without bonds) of one build.

    ``options``: the SpecimenOptions; ``setup``: the build's :class:`~warpdem.specimen.packing.Setup`;
    ``pressed``, ``compaction``: the results of stages 6 and 5; ``expansion``: the locator column's;
    ``started``: ``time.perf_counter()`` at the build's start (``generation_seconds`` ends before the
    axial profile, which is not part of the generation)."""
    model, state, mix = final.model, final.state, options.mix
    container, H = setup.container, setup.height
    pairs, plat_pair, overlap = network.pairs, network.platen_pair, network.overlap
    phase = model.particle_phase.numpy()
    x = state.particle_x.numpy()
    rad = model.particle_radius.numpy()
    V = container.volume
    vf = {}
    for i, c in enumerate(mix.components):
        if c.kind != "clump":
            continue
        vol = sum(
            templates.tpl[k].union_volume() * s**3
            for k, s, comp in zip(
                bodies.clump_template, bodies.clump_scale, bodies.clump_component, strict=True
            )
            if comp == i
        )
        vf[f"aggregate_{len(vf) + 1}"] = 100.0 * vol / V
    ph = np.asarray(bodies.sphere_phase)
    rr = np.asarray(bodies.sphere_radius)
    vf["fine_aggregate"] = (
        100.0 * float(np.sum(4.0 / 3.0 * math.pi * rr[ph == Phase.FINE_AGGREGATE] ** 3)) / V
    )
    vf["mortar_solid"] = 100.0 * float(np.sum(4.0 / 3.0 * math.pi * rr[ph == Phase.MORTAR] ** 3)) / V
    n_mortar = int(np.count_nonzero(ph == Phase.MORTAR))
    n_fine = int(np.count_nonzero(ph == Phase.FINE_AGGREGATE))
    n_pebbles = int(sum(templates.tpl[k].count for k in bodies.clump_template))
    particles = int(model.particle_count)
    spec = phase != Phase.PLATEN
    # Overlapping pebble pairs inside clumps (rigid: none of them is a contact the engine computes). An
    # overlap's sign does not change with the clump's scale, so it is counted once per template.
    internal_per_template = {
        key: overlapping_pairs(tpl.centers, tpl.radii) for key, tpl in templates.tpl.items()
    }
    clump_internal = int(sum(internal_per_template[k] for k in bodies.clump_template))
    n_specimen = int(np.count_nonzero(spec))
    n_specimen_contacts = int(np.count_nonzero(~plat_pair))
    xs = x[spec]
    if isinstance(container, Cylinder):
        diameter = 2.0 * float(np.max(np.hypot(xs[:, 0], xs[:, 1]) + rad[spec]))
    else:
        diameter = float(np.max(xs[:, 1] + rad[spec]) - np.min(xs[:, 1] - rad[spec]))
    bond_model, n_bonds = network.bond_model, network.bonds
    calibration = options.bonding.calibration
    summary = dict(
        particles=particles,
        clumps=len(bodies.clump_template),
        pebbles=n_pebbles,
        fine_aggregates=n_fine,
        mortar=n_mortar,
        platen_pebbles=final.platen_pebbles,
        bonds=n_bonds,
        contacts_per_particle=float(len(pairs)) / particles,
        height_mm=1e3 * (float(np.max(xs[:, 2] + rad[spec])) - float(np.min(xs[:, 2] - rad[spec]))),
        diameter_mm=1e3 * diameter,
        volume_fraction_percent=vf,
        max_overlap_mm=1e3 * float(overlap.max(initial=0.0)),
        generation_seconds=time.perf_counter() - started,
        device=str(setup.device),
        seed=int(options.seed),
        # diagnostics
        deterministic=bool(options.deterministic),
        target_height_mm=1e3 * H,
        target_diameter_mm=1e3 * (container.diameter if isinstance(container, Cylinder) else container.width),
        contacts=int(len(pairs)),
        bond_gap_tolerance_mm=1e3 * bond_model.bond_gap_tolerance,
        bond_radius_multiplier=bond_model.radius_multiplier,
        touching_contacts_per_particle=float(len(network.touching)) / particles,
        bonds_per_particle=float(n_bonds) / particles,
        specimen_contacts_per_particle=n_specimen_contacts / max(n_specimen, 1),
        press_steps=pressed.press_steps,
        press_rounds=pressed.press_rounds,
        platen_distance_mm=1e3 * final.platen_distance,
        # The paper's 39,208 particles / 150,659 contacts (docs/spec.md §7) match these counts: specimen
        # particles without the platen pebbles, and contacts with the clump-internal pebble pairs (see
        # docs/specimen.md, "How the paper counts").
        specimen_particles=n_specimen,
        clump_internal_contacts=clump_internal,
        contacts_per_particle_with_clump_internal=(n_specimen_contacts + clump_internal) / max(n_specimen, 1),
        specimen_contacts=n_specimen_contacts,
        bond_classes=network.bond_classes,
        max_overlap_specimen_mm=1e3 * float(overlap[~plat_pair].max(initial=0.0)),
        target_volume_fraction_percent={
            **{
                f"aggregate_{j + 1}": c.volume_percent
                for j, c in enumerate([c for c in mix.components if c.kind == "clump"])
            },
            "fine_aggregate": float(sum(c.volume_percent for c in mix.components if c.kind == "sphere")),
        },
        mortar_removed=pressed.removed,
        press_trim=options.press.trim,
        locator_column_expansion=expansion,
        compaction_steps=compaction.steps + pressed.steps,
        compaction_rounds=compaction.rounds,
        stage_seconds=stage_seconds,
        group=options.group,
        scale=float(options.scale),
        calibration=None if calibration is None else calibration.name,
    )
    # Bond capacity of cross-sections and solid fraction of slabs along z, the ends (10 % of the height
    # each) against the interior (docs/specimen.md, "Axial profile").
    profile: AxialProfile | None = None if model.bonds is None else axial_profile(model, state)
    summary["axial_profile"] = None if profile is None else profile.summary(end_depth=0.1 * H)
    return summary, profile


def overlapping_pairs(centers: np.ndarray, radii: np.ndarray) -> int:
    """Number of pebble pairs of one clump that overlap or touch (gap <= 1e-8 of the pebble size)."""
    d = np.linalg.norm(centers[:, None, :] - centers[None, :, :], axis=2)
    gap = d - (radii[:, None] + radii[None, :])
    return int(np.count_nonzero(np.triu(gap <= 1e-8 * float(radii.max()), 1)))
