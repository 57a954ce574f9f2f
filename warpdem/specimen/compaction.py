"""The packing stages of a specimen build (docs/specimen.md, "Specimen assembly", stages 5-6): the soft
gravity compaction with its top-up rounds, then trim, lid press and relaxation with its press rounds.

Both pack on soft, frictionless copies of the group's materials (:func:`soft_materials`) against rigid
container walls; each stage's retry loop stays inside it.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

import numpy as np

from ..materials import Material
from ..model import Phase
from ..solver import Solver
from .bodies import Bodies, Templates, container_walls, make_builder, read_back, rigid_material, tops
from .options import TRIM_MODES, UPPER_TRIM_FRACTION
from .packing import Setup, mortar_sites

__all__ = ["Compaction", "Pressed", "compact", "settle", "soft_materials", "trim_and_press", "trim_keep"]

#: WARPDEM_SPECIMEN_DEBUG=1 prints the settling speed every block (why a packing does not settle).
_DEBUG = bool(os.environ.get("WARPDEM_SPECIMEN_DEBUG"))


def soft_materials(setup: Setup) -> tuple[Material, Material]:
    """(mortar, aggregate) of the packing: frictionless, Young's moduli x ``compaction.stiffness`` (the
    packing is quasi-static: a softer contact allows a longer step and the overlaps stay far below the
    limits)."""
    k = setup.options.compaction.stiffness
    mortar, agg = setup.mortar, setup.aggregate
    return (
        dataclasses.replace(mortar.with_friction(0.0), youngs_modulus=mortar.youngs_modulus * k),
        dataclasses.replace(agg.with_friction(0.0), youngs_modulus=agg.youngs_modulus * k),
    )


def _gravity(setup: Setup) -> float:
    """Gravity of the packing [m/s²]."""
    return 9.81 * float(setup.options.compaction.gravity)


@dataclass(frozen=True)
class Compaction:
    """Stage 5's result: the compacted ``bodies``, the top z [m] of each of their spheres, the steps and
    rounds taken."""

    bodies: Bodies
    sphere_top: np.ndarray
    steps: int
    rounds: int


def compact(setup: Setup, templates: Templates, bodies: Bodies, bar=None) -> Compaction:
    """Stage 5: gravity (``compaction.gravity``) on all free bodies in a cylinder wall (or four side planes
    for a prism) and a floor, soft materials, local damping ``compaction.damping``, until the kinetic
    energy is small (:func:`settle`). If the packed mortar does not reach the target height, one more
    lattice of mortar is added above it and the compaction repeats (``compaction.max_rounds`` in all).
    ``bodies`` is updated in place; ``bar``: a tqdm bar of steps."""
    opt, packing = setup.options.compaction, setup.options.packing
    g, H, soft = _gravity(setup), setup.height, soft_materials(setup)
    r_m, v_m, spacing = setup.mortar_radius, setup.mortar_volume, setup.spacing
    steps_total = 0
    rounds = 0
    while True:
        rounds += 1
        b, m_id, a_id, cids, sids, tids = make_builder(bodies, templates, soft[0], soft[1], (0, 0, -g))
        container_walls(b, setup.container, rigid_material(b, soft[0]))
        model = b.finalize(setup.device)
        state = model.state()
        steps, _ = settle(model, state, g, H, opt.max_steps, opt.damping, opt.settle_tolerance, bar,
                          deterministic=setup.options.deterministic)  # fmt: skip
        steps_total += steps
        read_back(bodies, model, state, b, cids, sids, tids, setup.aggregate.density)
        sphere_top, clump_top = tops(bodies, templates, b, tids, setup.aggregate.density)
        is_mortar = np.asarray(bodies.sphere_phase) == Phase.MORTAR
        top_mortar = float(sphere_top[is_mortar].max()) if np.any(is_mortar) else 0.0
        if top_mortar >= H or rounds >= opt.max_rounds:
            return Compaction(bodies, sphere_top, steps_total, rounds)
        # top up: another lattice above the current surface
        missing = (H - top_mortar) * setup.area * packing.mortar_packing / v_m * packing.mortar_surplus + 1
        zt = top_mortar + spacing
        z1 = zt + missing * spacing**3 / setup.area * 1.3 + 2 * spacing
        extra = mortar_sites(setup.container, zt, z1, spacing, r_m, [], [], setup.rng,
                             setup.jitter)[: int(math.ceil(missing))]  # fmt: skip
        bodies.sphere_pos.extend(extra)
        bodies.sphere_radius.extend([r_m] * len(extra))
        bodies.sphere_phase.extend([int(Phase.MORTAR)] * len(extra))


@dataclass(frozen=True)
class Pressed:
    """Stage 6's result: the pressed ``bodies``; ``removed`` mortar spheres trimmed; the lid's steps and
    presses; ``lid_z`` [m], where the lid stopped (None without a lid); ``steps``, all steps of the
    stage (lid travel and settling)."""

    bodies: Bodies
    removed: int
    press_steps: int
    press_rounds: int
    lid_z: float | None
    steps: int


def trim_keep(sphere_top, sphere_z, is_mortar, height, margin, mode="top", rng=None) -> np.ndarray:
    """Which spheres the trim keeps (bool per sphere). N = the mortar spheres whose top ``sphere_top``
    [m] lies above ``(1 + margin)`` x ``height`` [m]; every ``mode`` removes N mortar spheres and no other
    (PressOptions.trim): ``"top"`` those N; ``"random"`` N drawn by ``rng`` among all mortar spheres;
    ``"upper"`` N drawn among the mortar spheres whose centre ``sphere_z`` [m] is above (1 -
    UPPER_TRIM_FRACTION) x ``height`` (the N highest mortar spheres' tops if fewer qualify)."""
    is_mortar = np.asarray(is_mortar, dtype=bool)
    sphere_top = np.asarray(sphere_top)
    # the negated <= of the original rule, so that "top" keeps exactly the spheres it always kept
    above = is_mortar & ~(sphere_top <= height * (1.0 + margin))
    keep = ~above
    if mode == "top":
        return keep
    n = int(np.count_nonzero(above))
    if mode == "random":
        pool = np.flatnonzero(is_mortar)
    elif mode == "upper":
        pool = np.flatnonzero(is_mortar & (np.asarray(sphere_z) > height * (1.0 - UPPER_TRIM_FRACTION)))
        if len(pool) < n:
            mortar = np.flatnonzero(is_mortar)
            pool = mortar[np.argsort(-sphere_top[mortar], kind="stable")[:n]]
    else:
        raise ValueError(f"trim mode = {mode!r}; allowed: one of {TRIM_MODES}")
    keep = np.ones(len(sphere_top), dtype=bool)
    if n:
        keep[np.sort(rng.choice(pool, n, replace=False))] = False
    return keep


def trim_and_press(setup: Setup, templates: Templates, compaction: Compaction, bar=None) -> Pressed:
    """Stage 6: the mortar spheres whose top lies above ``(1 + press.margin)`` x the target height are
    counted and as many mortar spheres are removed, by default those (``press.trim``, :func:`trim_keep`;
    only mortar: fine aggregates are part of the gradation, the lid presses them down); a lid (plane wall)
    then descends from the top of the packing (clumps included) to the target height at ``press.speed``
    x sqrt(g H), stops there (its velocity set to zero) and the packing settles again under gravity
    against it. The particles sink into floor and lid by their (soft) contact overlaps: while the loaded
    packing stands more than ``press.height_tolerance`` above H, the lid presses again lower by the excess
    (``press.max_rounds`` presses in all). ``press.speed = 0``: trim only."""
    opt, H = setup.options.press, setup.height
    bodies = compaction.bodies
    is_mortar = np.asarray(bodies.sphere_phase) == Phase.MORTAR
    keep = trim_keep(compaction.sphere_top, np.asarray(bodies.sphere_pos).reshape(-1, 3)[:, 2], is_mortar,
                     H, opt.margin, opt.trim, setup.rng)  # fmt: skip
    removed = int(np.count_nonzero(~keep))
    bodies.sphere_pos = [p for p, k in zip(bodies.sphere_pos, keep, strict=True) if k]
    bodies.sphere_radius = [r for r, k in zip(bodies.sphere_radius, keep, strict=True) if k]
    bodies.sphere_phase = [p for p, k in zip(bodies.sphere_phase, keep, strict=True) if k]
    press = Press(setup, templates, bodies, bar)
    press_steps = 0
    target = H
    press_rounds = 0
    lid_z = None
    if opt.speed > 0.0:
        while press_rounds < opt.max_rounds:
            press_rounds += 1
            lid_steps, lid_z, height = press.press(target)
            press_steps += lid_steps
            excess = height - H
            if excess <= opt.height_tolerance:
                break
            target -= excess
    return Pressed(bodies, removed, press_steps, press_rounds, lid_z, press.steps)


def settle(
    model, state, gravity, height, max_steps, damping, ke_tol, bar=None, block=500, deterministic=False
):
    """Run until the mean speed sqrt(2 KE / M) is below ``ke_tol`` x sqrt(g H) for two blocks of ``block``
    steps, at most ``max_steps``; returns (steps taken, the solver)."""
    solver = Solver(model, damping=damping, deterministic=deterministic)
    total_mass = solver.total_mass
    v_ref = math.sqrt(gravity * height)
    steps = 0
    calm = 0
    while steps < max_steps:
        n = min(block, max_steps - steps)
        solver.advance(state, n)
        steps += n
        if bar is not None:
            bar.update(n)
        v = math.sqrt(2.0 * solver.kinetic_energy(state) / max(total_mass, 1e-300))
        if _DEBUG:
            print(f"settle: step {steps} dt {float(state.dt.numpy()[0]):.3g} v/v_ref {v / v_ref:.3g}")
        if v < ke_tol * v_ref:
            calm += 1
            if calm >= 2:
                break
        else:
            calm = 0
    return steps, solver


class Press:
    """Press the packing (``bodies``, updated in place) with a rigid lid to a height, and let it settle."""

    def __init__(self, setup: Setup, templates: Templates, bodies: Bodies, bar=None):
        self.setup, self.templates, self.bodies, self.bar = setup, templates, bodies, bar
        self.soft = soft_materials(setup)
        self.g = _gravity(setup)
        self.steps = 0

    def _model(self, gravity: float, lid_z=None, lid_speed=0.0):
        b, m_id, a_id, cids, sids, tids = make_builder(
            self.bodies, self.templates, self.soft[0], self.soft[1], (0, 0, -gravity)
        )
        wall_id = rigid_material(b, self.soft[0])
        container_walls(b, self.setup.container, wall_id)
        lid = None
        if lid_z is not None:
            lid = b.add_plane((0.0, 0.0, lid_z), (0.0, 0.0, -1.0), wall_id, velocity=(0.0, 0.0, -lid_speed))
        model = b.finalize(self.setup.device)
        return model, model.state(), lid, (b, cids, sids, tids)

    def _top(self) -> float:
        b = make_builder(self.bodies, self.templates, self.soft[0], self.soft[1], (0, 0, 0))
        sphere_top, clump_top = tops(self.bodies, self.templates, b[0], b[5], self.setup.aggregate.density)
        return float(max(sphere_top.max(initial=0.0), clump_top.max(initial=0.0)))

    def press(self, target: float) -> tuple[int, float, float]:
        """Lower a lid from the top of the packing to ``target`` [m] at press.speed x sqrt(g H), hold it
        there and settle under gravity; returns (lid steps, lid height [m], packing height [m]: top of the
        highest particle minus bottom of the lowest)."""
        setup = self.setup
        opt, H, density = setup.options.compaction, setup.height, setup.aggregate.density
        top = self._top()
        speed = setup.options.press.speed * math.sqrt(self.g * H)
        model, state, lid, (b, cids, sids, tids) = self._model(self.g, max(top, target), speed)
        solver = Solver(model, damping=opt.damping, deterministic=setup.options.deterministic)
        lid_steps = 0
        while lid_steps < opt.max_steps and float(state.wall_point.numpy()[lid][2]) > target:
            solver.advance(state, 100)
            lid_steps += 100
            if self.bar is not None:
                self.bar.update(100)
        vel = model.wall_velocity.numpy().copy()
        vel[lid] = 0.0
        model.assign("wall_velocity", vel)
        steps, _ = settle(model, state, self.g, H, opt.max_steps, opt.damping, opt.settle_tolerance, self.bar,
                          deterministic=setup.options.deterministic)  # fmt: skip
        self.steps += lid_steps + steps
        read_back(self.bodies, model, state, b, cids, sids, tids, density)
        x, r = state.particle_x.numpy(), model.particle_radius.numpy()
        height = float(np.max(x[:, 2] + r) - np.min(x[:, 2] - r))
        return lid_steps, float(state.wall_point.numpy()[lid][2]), height
