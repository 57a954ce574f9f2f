"""Specimen assembly: aggregates from locators, engine-packed mortar, bonds, platens (docs/spec.md §1, §7).

:func:`build` is a pipeline of typed stages (docs/specimen.md, "Specimen assembly"), each a function of
small typed objects with its retry loop inside it:

====================  ==========================================================  ====================
stage                 function                                                     result
====================  ==========================================================  ====================
set-up                :func:`~warpdem.specimen.packing.prepare`                    ``Setup``
templates             :func:`~warpdem.specimen.packing.load_templates`             ``Templates``
locators              :func:`~warpdem.specimen.packing.place_column_locators`      ``LocatorColumn``
aggregates            :func:`~warpdem.specimen.packing.place_aggregates`           ``Aggregates``
mortar                :func:`~warpdem.specimen.packing.add_mortar`                 ``Bodies``
compaction            :func:`~warpdem.specimen.compaction.compact`                 ``Compaction``
trim + relax          :func:`~warpdem.specimen.compaction.trim_and_press`          ``Pressed``
final model           :func:`final_model`                                          ``FinalModel``
bonds                 :func:`bond`                                                 ``BondNetwork``
summary               :func:`~warpdem.specimen.summary.summarize`                  dict
====================  ==========================================================  ====================

What is built is a :class:`~warpdem.specimen.options.SpecimenOptions`; :func:`build_specimen` is the
same build from a preset and flat keywords (the older interface, kept for the command line, ensembles
and scripts).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..bonds import find_bond_pairs, install_bonds
from ..model import Model, Phase, State
from .bodies import Templates, make_builder, tops
from .compaction import Pressed, compact, trim_and_press
from .gradation import Cylinder, Prism
from .options import FLAT_KEYWORDS, MORTAR_DIAMETER, SpecimenOptions, specimen_options
from .packing import Setup, add_mortar, load_templates, place_aggregates, place_column_locators, prepare
from .platens import add_platens
from .summary import SUMMARY_KEYS, BondNetwork, FinalModel, summarize

__all__ = ["MORTAR_DIAMETER", "SpecimenResult", "SUMMARY_KEYS", "bond", "build", "build_specimen",
           "final_model"]  # fmt: skip


@dataclass
class SpecimenResult:
    """What :func:`build` and :func:`build_specimen` return.

    Attributes:
        model: the final :class:`~warpdem.model.Model` (real materials, platens, bonds attached).
        state: its :class:`~warpdem.model.State` at the packed configuration (velocities zero).
        summary: dict with :data:`SUMMARY_KEYS` plus diagnostics (``stage_seconds``, ``compaction_steps``,
            ``bond_classes``, ``target_height_mm``, ``axial_profile``, ...: :mod:`warpdem.specimen.summary`).
        platens: builder indices (bottom, top) of the platens, or None; ``platen_bodies``: their stored
            body indices in ``model``.
        container: the (scaled) container.
        extra: ``"axial_profile"``: the :class:`~warpdem.specimen.profile.AxialProfile` of a bonded specimen.
    """

    model: Model
    state: State
    summary: dict
    container: Cylinder | Prism
    platens: tuple[int, int] | None = None
    platen_bodies: tuple[int, int] | None = None
    extra: dict = field(default_factory=dict)


def final_model(setup: Setup, templates: Templates, pressed: Pressed) -> FinalModel:
    """Stage 7, final model: the packed positions with the group's real materials, no gravity, no walls,
    and the platens (``options.platens``: :func:`~warpdem.specimen.platens.add_platens` or the given
    function) in the places of floor and lid: the end particles lie on them with the overlaps of the
    packing (the loading tests make those contacts stress-free, see docs/loading.md)."""
    bodies, platens = pressed.bodies, setup.options.platens
    b, m_id, a_id, cids, sids, tids = make_builder(bodies, templates, setup.mortar, setup.aggregate,
                                                   (0.0, 0.0, 0.0))  # fmt: skip
    sphere_top, clump_top = tops(bodies, templates, b, tids, setup.aggregate.density)
    top = float(max(sphere_top.max(initial=0.0), clump_top.max(initial=0.0)))
    distance = top if pressed.lid_z is None else pressed.lid_z
    platen_ids = None
    if platens:
        make_platens = platens if callable(platens) else add_platens
        platen_ids = make_platens(b, setup.container, 0.0, distance, m_id)
    model = b.finalize(setup.device)
    n_platen = int(np.count_nonzero(model.particle_phase.numpy() == Phase.PLATEN))
    return FinalModel(model, model.state(), platen_ids, n_platen, distance)


def bond(setup: Setup, final: FinalModel) -> BondNetwork:
    """Stage 7, bonds: the pairs within the bond gap (``bonding.gap``, never below the BondModel's own
    tolerance) and, with ``bonding.install``, bonds between them (:func:`~warpdem.bonds.install_bonds`
    with the group's BondModel, its gap tolerance raised to the bond gap: PFC-style bonding of the pairs
    that touch after compaction), platen pairs only with ``bonding.platen_bonds``."""
    model, state, bonding = final.model, final.state, setup.options.bonding
    bond_model = setup.bond_model
    phase = model.particle_phase.numpy()
    gap = max(float(bonding.gap), bond_model.bond_gap_tolerance)
    touching = find_bond_pairs(model, state, bond_model.bond_gap_tolerance)
    pairs = find_bond_pairs(model, state, gap)
    bond_model = dataclasses.replace(bond_model, bond_gap_tolerance=gap)
    x = state.particle_x.numpy()
    rad = model.particle_radius.numpy()
    plat_pair = (phase[pairs[:, 0]] == Phase.PLATEN) | (phase[pairs[:, 1]] == Phase.PLATEN)
    overlap = rad[pairs[:, 0]] + rad[pairs[:, 1]] - np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    classes, count = {}, 0
    if bonding.install:
        bond_pairs = pairs if bonding.platen_bonds else pairs[~plat_pair]
        bonds = install_bonds(model, state, bond_model, seed=int(setup.options.seed), pairs=bond_pairs)
        classes, count = bonds.class_counts(), int(bonds.count)
    return BondNetwork(pairs, touching, plat_pair, overlap, bond_model, count, classes)


class _Progress:
    """Stage timing (``summary["stage_seconds"]``) and the tqdm bars of a build."""

    def __init__(self, names, enabled: bool):
        from tqdm.auto import tqdm

        self._tqdm, self.enabled = tqdm, enabled
        self.outer = tqdm(total=len(names), desc="specimen", disable=not enabled, leave=False)
        self.seconds: dict[str, float] = {}

    def run(self, name, stage, *args):
        """``stage(*args)``, timed as ``name``."""
        self.outer.set_postfix_str(name)
        t0 = time.perf_counter()
        result = stage(*args)
        self.seconds[name] = time.perf_counter() - t0
        self.outer.update(1)
        return result

    def bar(self, total: int, desc: str):
        return self._tqdm(total=total, desc=desc, disable=not self.enabled, leave=False)


def build(
    options: SpecimenOptions, device="cpu", template_cache=None, progress: bool = True
) -> SpecimenResult:
    """Build the bonded specimen of ``options`` on the Warp ``device`` (the packing's and the returned
    model's); ``template_cache``: directory of the HDF5 template cache (default:
    ``load_or_make_template``'s); ``progress``: tqdm bars per stage. Same options and seed, same
    specimen (on a GPU only with ``options.deterministic``)."""
    started = time.perf_counter()
    setup = prepare(options, device)
    names = ["templates", "locators", "aggregates", "mortar", "compaction", "trim + relax", "final model"]
    if options.bonding.install:
        names.append("bonds")
    p = _Progress(names, progress)
    templates = p.run("templates", load_templates, setup, template_cache)
    located = p.run("locators", place_column_locators, setup, templates)
    aggregates = p.run("aggregates", place_aggregates, setup, templates, located)
    bodies = p.run("mortar", add_mortar, setup, aggregates)
    c = options.compaction
    steps_bar = p.bar(c.max_steps * c.max_rounds, "compaction steps")
    compaction = p.run("compaction", compact, setup, templates, bodies, steps_bar)
    pressed = p.run("trim + relax", trim_and_press, setup, templates, compaction, steps_bar)
    steps_bar.close()
    final = p.run("final model", final_model, setup, templates, pressed)
    network = p.run("bonds", bond, setup, final) if options.bonding.install else bond(setup, final)
    p.outer.close()
    summary, profile = summarize(options, setup, templates, pressed.bodies, final, network, pressed=pressed,
                                 compaction=compaction, expansion=located.expansion, stage_seconds=p.seconds,
                                 started=started)  # fmt: skip
    model = final.model
    platen_bodies = None
    if final.platens is not None:
        platen_bodies = (model.body_index(final.platens[0]), model.body_index(final.platens[1]))
    extra = {} if profile is None else {"axial_profile": profile}  # the pictures draw it without redoing it
    return SpecimenResult(model, final.state, summary, setup.container, final.platens, platen_bodies, extra)


def build_specimen(
    preset="CA",
    scale: float = 1.0,
    seed: int = 0,
    device="cpu",
    template_cache=None,
    progress: bool = True,
    *,
    group: str | None = None,
    platens=True,
    calibration=None,
    deterministic: bool = False,
    template_seed: int | None = None,
    install: bool | None = None,
    platen_bonds: bool | None = None,
    mortar_packing: float | None = None,
    mortar_surplus: float | None = None,
    lattice_spacing: float | None = None,
    compaction_gravity: float | None = None,
    compaction_stiffness: float | None = None,
    compaction_damping: float | None = None,
    settle_tolerance: float | None = None,
    max_compaction_steps: int | None = None,
    max_rounds: int | None = None,
    locator_attempts: int | None = None,
    max_expansion: float | None = None,
    press_speed: float | None = None,
    press_margin: float | None = None,
    bond_gap_tolerance: float | None = None,
    bond_radius_multiplier: float | None = None,
    height_tolerance: float | None = None,
    max_press_rounds: int | None = None,
    press_trim: str | None = None,
) -> SpecimenResult:
    """Build a bonded concrete specimen with platens: :func:`build` of
    :func:`~warpdem.specimen.options.specimen_options` (preset, scale, seed and the keywords below; a
    keyword left ``None`` takes its option's default). A bad value raises a ValidationError naming the
    keyword.

    Args:
        preset: ``"CA"``/``"CB"`` (Table 2 mix in its Φ72 mm cylinder, docs/spec.md §7), or a
            ``(container, mix)`` pair (:class:`Cylinder` or :class:`Prism`, :class:`Mix`).
        scale: factor on the container's dimensions only (particle sizes unchanged), in (0, 1] typically.
        seed: seed of locators, lattice jitter and bond variation (same seed, same specimen: on a GPU only
            with ``deterministic``).
        device: Warp device of the packing and of the returned model.
        template_cache: directory of the HDF5 template cache (default: ``load_or_make_template``'s).
        progress: show tqdm bars per stage.
        group: material group (``"CA"``/``"CB"``: mortar, aggregate and bond model of
            :data:`~warpdem.bond_params.GROUP_PRESETS`); default the preset's, else ``"CA"``.
        platens: add the two platens (True: :func:`add_platens`; or a function with its signature, e.g.
            :func:`warpdem.specimen.mortar.shear_plates`); False: none.
        install: install bonds; platen_bonds: bond platen contacts too
            (:class:`~warpdem.specimen.options.BondingOptions`).
        template_seed, locator_attempts, max_expansion, mortar_packing, mortar_surplus, lattice_spacing:
            :class:`~warpdem.specimen.options.PackingOptions`; compaction_gravity, compaction_stiffness,
            compaction_damping, settle_tolerance, max_compaction_steps, max_rounds:
            :class:`~warpdem.specimen.options.CompactionOptions`; press_margin, press_speed (lid speed /
            sqrt(g H); 0: no lid), height_tolerance [m], max_press_rounds, press_trim (which mortar
            spheres the trim removes: ``"random"``, the default, ``"top"``, ``"upper"``):
            :class:`~warpdem.specimen.options.PressOptions` (units, ranges and defaults there).
        bond_gap_tolerance: the bond gap [m] within which pairs are bonded (and counted in
            ``contacts_per_particle``), ``BondingOptions.gap``; ``None``: its default, 0.05 x mortar
            radius; never below the BondModel's own tolerance.
        bond_radius_multiplier: λ̄ of the installed bonds (R̄ = λ̄ sqrt(R_A R_B)), in (0, 100]; default
            the group's calibrated value :data:`~warpdem.bond_params.CALIBRATED_RADIUS_MULTIPLIER` (a
            deviation from Eq. 1, see docs/validation.md); 1 gives the paper's bond radius.
        calibration: a :class:`~warpdem.calibration.Calibration`, a preset name or a calibration file
            (docs/calibration.md): its λ̄ and bond strength factors replace the defaults; its group is the
            default ``group``. Not together with ``bond_radius_multiplier``.
        deterministic: pack with the solver's fixed-order sums (:class:`~warpdem.solver.SolverOptions`),
            so that a GPU build is the same from run to run for one seed. Without it a GPU build's
            contact sums (atomics) add in a varying order and two builds of one seed differ. CPU builds
            are reproducible either way (one thread adds in one order); on the CPU the flag only costs time.

    Returns:
        :class:`SpecimenResult`.
    """
    given = locals()
    flat = {key: given[key] for key in FLAT_KEYWORDS}
    options = specimen_options(preset, scale, seed, group=group, calibration=calibration, platens=platens,
                               deterministic=deterministic, **flat)  # fmt: skip
    return build(options, device=device, template_cache=template_cache, progress=progress)
