"""Verification cases of the modified parallel bond (MPB, MODEL.md §3-4, §10): two balls and closed forms.

Every case uses the same two-ball rig: pairs of equal mortar spheres (R = 1.33 mm, ``MORTAR_CA``,
``Phase.MORTAR``), touching along a generic direction n0, both *kinematic*: ball A of each pair stays
put, ball B moves at a prescribed velocity (translation) or spins at a prescribed angular velocity
(the bond kinematics use the spheres' spin). One bond per pair, no random variation
(strength_cv = modulus_cv = 0), float64, a fixed step, no damping, so the closed forms of
:func:`~warpdem.bond_params.two_ball_closed_forms` apply exactly. All cases build the same feature set
(kinematic spheres + bonds, no clumps, no walls, damping off), so the kernels compile once.

What is measured, and when (kernels/bonds.py runs once per step, before the bodies move):

* the bond's action is read as the *reaction on A* (``state.body_force`` / ``body_torque`` of A after a
  step); A's torque includes the lever (c - x_A) x F_A, which is subtracted where a moment is wanted;
* the normal force of a step comes from the positions at the *start* of that step (recorded before the
  step), while the incremental shear force, bending and twisting moments of a step already include that
  step's increment (velocity x dt), so they match the displacement / rotation *after* the step;
* a failure is tested after the update of its step; the crack event's ``step`` is that step's index, so
  the opening at failure is the opening at the start of the event step, the rotation or sliding at
  failure the one after it.

Every case is ``case_<name>(device) -> list[Check]``; :data:`BOND_CASES` lists them by their fixed names.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from warpdem.bond_params import BOND_CA, ContactClass, two_ball_closed_forms
from warpdem.bonds import install_bonds
from warpdem.builder import ModelBuilder
from warpdem.materials import MORTAR_CA
from warpdem.model import Phase
from warpdem.solver import Solver

from .core import Check, check_below, check_close, check_true

RADIUS = 1.33e-3  #: mortar sphere radius [m] (diameter 2.66 mm)
DT = 1.0e-6  #: fixed step [s]; with kinematic bodies only the increment v dt matters
#: The Group CA mortar bond without random variation, so that every closed form is exact.
BOND = dataclasses.replace(BOND_CA, strength_cv=0.0, modulus_cv=0.0)
#: Closed forms of one mortar-mortar and one ITZ bond of the rig (MODEL.md §10).
MORTAR = two_ball_closed_forms(BOND, RADIUS, RADIUS, ContactClass.MORTAR, MORTAR_CA, MORTAR_CA)
ITZ = two_ball_closed_forms(BOND, RADIUS, RADIUS, ContactClass.ITZ, MORTAR_CA, MORTAR_CA)

# A generic bond axis (not a coordinate axis, so component mix-ups show) and a right-handed frame on it.
NORMAL = np.array([1.0, 2.0, 2.0]) / 3.0  #: n0, from A to B
TANGENT = np.array([0.0, 1.0, -1.0]) / math.sqrt(2.0)  #: t0, a sliding direction, t0 . n0 = 0
BINORMAL = np.cross(NORMAL, TANGENT)  #: b0 = n0 x t0, a bending axis
ORIGIN = np.array([0.01, 0.02, 0.03])  #: ball A of pair 0 (off the origin, so lever arms are exercised)
PAIR_SPACING = np.array([0.0, 0.0, 8.0 * RADIUS])  #: offset between pairs (no pair sees another)

STEPS_PER_BLOCK = 50
#: Relative slack on "within one loading step" (rounding of positions summed over ~1e3 steps).
STEP_SLACK = 1.0e-6

MODE_TENSION, MODE_COMPRESSION, MODE_SHEAR = 0, 1, 2
STATUS_INTACT, STATUS_RESIDUAL, STATUS_BROKEN = 0, 1, 2


# ------------------------------------------------------------------------------------------------ rig
@dataclasses.dataclass
class _Record:
    """Per-step samples of a rig run: step index, positions at the start of the step, reactions after it,
    and the bond state after it (numpy, stacked over the recorded steps)."""

    step: np.ndarray  # (m,)
    x: np.ndarray  # (m, bodies, 3) positions at the start of the step [m]
    force: np.ndarray  # (m, bodies, 3) force sums of the step [N]
    torque: np.ndarray  # (m, bodies, 3) torque sums of the step [N m]
    bond: dict  # name -> (m, bonds, ...) bond state after the step


class _Rig:
    """``count`` pairs of kinematic mortar spheres (A fixed, B driven), one bond per pair."""

    def __init__(self, device: str, count: int, classes=None):
        builder = ModelBuilder()
        mat = builder.add_material(MORTAR_CA)
        handles = []
        for k in range(count):
            xa = ORIGIN + k * PAIR_SPACING
            a = builder.add_sphere(xa, RADIUS, mat, kinematic=True, phase=Phase.MORTAR)
            b = builder.add_sphere(xa + 2.0 * RADIUS * NORMAL, RADIUS, mat, kinematic=True, phase=Phase.MORTAR)
            handles.append((a, b))
        model = builder.finalize(device)
        state = model.state()
        self.ia = np.array([model.body_index(a) for a, _ in handles])
        self.ib = np.array([model.body_index(b) for _, b in handles])
        start = model.body_particle_start.numpy()
        pairs = np.stack([start[self.ia], start[self.ib]], axis=1)
        self.bonds = install_bonds(model, state, BOND, pairs=pairs, classes=classes)
        bi, bj = self.bonds.i.numpy(), self.bonds.j.numpy()
        self.bond = np.array(
            [
                int(np.flatnonzero((np.minimum(bi, bj) == min(p)) & (np.maximum(bi, bj) == max(p)))[0])
                for p in pairs.tolist()
            ]
        )
        self.overlap0 = self.bonds.overlap0.numpy()[self.bond]
        self.model = model
        self.state = state
        self.solver = Solver(model, dt=DT, damping=0.0, steps_per_block=STEPS_PER_BLOCK)
        self.x0 = state.body_q.numpy().copy()

    # -- driving
    def drive(self, pair: int, velocity=(0.0, 0.0, 0.0), spin=(0.0, 0.0, 0.0)) -> None:
        """Set ball B's prescribed velocity [m/s] and angular velocity [rad/s] from the next step on."""
        v = self.state.body_v.numpy().copy()
        w = self.state.body_w.numpy().copy()
        v[self.ib[pair]] = velocity
        w[self.ib[pair]] = spin
        self.state.body_v.assign(v)
        self.state.body_w.assign(w)

    def run(self, steps: int, every: int = 1) -> _Record:
        """Advance ``steps`` steps, sampling the last step of every ``every`` (``steps`` a multiple)."""
        if steps % every:
            raise ValueError("steps must be a multiple of every")
        s, solver = self.state, self.solver
        rows: dict[str, list] = {"step": [], "x": [], "force": [], "torque": []}
        bond_names = ("bond_status", "bond_shear", "bond_bending", "bond_twisting", "bond_opening_max",
                      "bond_opening_at_failure", "bond_force_at_max")
        bond_rows: dict[str, list] = {name: [] for name in bond_names}
        for _ in range(steps // every):
            if every > 1:
                solver.advance(s, every - 1)
            rows["step"].append(s.step)
            rows["x"].append(s.body_q.numpy().copy())
            solver.advance(s, 1)
            rows["force"].append(s.body_force.numpy().copy())
            rows["torque"].append(s.body_torque.numpy().copy())
            for name in bond_names:
                bond_rows[name].append(getattr(s, name).numpy().copy())
        return _Record(
            np.asarray(rows["step"]),
            np.asarray(rows["x"]),
            np.asarray(rows["force"]),
            np.asarray(rows["torque"]),
            {name[5:]: np.asarray(v) for name, v in bond_rows.items()},
        )

    # -- measuring
    def geometry(self, rec: _Record, pair: int) -> dict:
        """Pair geometry at the start of each recorded step: n (A to B), overlap, opening, contact point."""
        xa = rec.x[:, self.ia[pair]]
        xb = rec.x[:, self.ib[pair]]
        d = xb - xa
        dist = np.linalg.norm(d, axis=1)
        n = d / dist[:, None]
        overlap = 2.0 * RADIUS - dist
        c = xa + n * (RADIUS - 0.5 * overlap)[:, None]
        return dict(n=n, overlap=overlap, opening=self.overlap0[pair] - overlap, c=c, xa=xa, xb=xb)

    def reaction(self, rec: _Record, pair: int) -> tuple[np.ndarray, np.ndarray]:
        """(force on A, bond moment on A = torque on A minus the lever (c - x_A) x F_A) per recorded step."""
        g = self.geometry(rec, pair)
        f = rec.force[:, self.ia[pair]]
        t = rec.torque[:, self.ia[pair]]
        return f, t - np.cross(g["c"] - g["xa"], f)

    def displacement_after(self, rec: _Record, pair: int) -> np.ndarray:
        """Displacement of B since the start, after each recorded step [m]."""
        return rec.x[:, self.ib[pair]] - self.x0[self.ib[pair]] + self.state.body_v.numpy()[self.ib[pair]] * DT

    def events(self, pair: int) -> dict:
        """The crack events of ``pair``'s bond so far."""
        ev = self.solver.crack_events()
        mask = ev["bond"] == self.bond[pair]
        return {k: v[mask] for k, v in ev.items()}

    def status(self, pair: int) -> int:
        return int(self.state.bond_status.numpy()[self.bond[pair]])


# -------------------------------------------------------------------------------------------- helpers
def _max_rel(got, expected) -> float:
    got = np.asarray(got, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    if got.size == 0 or not np.all(np.isfinite(got)):
        return math.inf
    return float(np.max(np.abs(got - expected) / np.abs(expected)))


def _check_within_step(case: str, quantity: str, threshold: float, got: float, increment: float) -> Check:
    """Failure at ``got`` within one loading increment past the closed-form ``threshold``.

    Passes when threshold <= got <= threshold + increment (with a relative slack of STEP_SLACK on both
    ends); ``rel_error`` is |got - threshold| / threshold and ``tolerance`` one increment relative.
    """
    got = float(got)
    slack = STEP_SLACK * abs(threshold)
    ok = math.isfinite(got) and threshold - slack <= got <= threshold + increment + slack
    err = abs(got - threshold) / abs(threshold) if math.isfinite(got) else math.inf
    return Check(case, quantity, float(threshold), got, err, float(increment / abs(threshold)), bool(ok))


def _event_checks(case: str, rig: _Rig, pair: int, mode: int, cf: dict, cls: ContactClass) -> tuple:
    """Checks on the one crack event of ``pair``: count, mode, class, strengths. Returns (checks, event)."""
    ev = rig.events(pair)
    count = len(ev["bond"])
    mode_names = {MODE_TENSION: "tension", MODE_COMPRESSION: "compression", MODE_SHEAR: "shear"}
    checks = [check_close(case, "crack events of the bond", 1.0, count, 0.0)]
    if count == 0:
        return checks, None
    e = {k: v[0] for k, v in ev.items()}
    checks += [
        check_true(case, f"failure mode {mode} ({mode_names[mode]})", int(e["mode"]) == mode, int(e["mode"])),
        check_true(case, f"event class {int(cls)} ({cls.name})", int(e["contact_class"]) == int(cls),
                   int(e["contact_class"])),
        check_close(case, "event tensile strength [Pa]", cf["tensile_strength"], e["tensile"], 1e-12),
        check_close(case, "event compressive strength [Pa]", cf["compressive_strength"], e["compressive"], 1e-12),
    ]
    return checks, e


def _fail_increment(threshold: float, steps: float = 1000.37) -> float:
    """A loading increment that reaches ``threshold`` after ``steps`` steps (not on a step boundary)."""
    return threshold / steps


# --------------------------------------------------------------------------------------- stiffness
def case_bond_tension_stiffness(device: str = "cpu") -> list[Check]:
    """Normal force per opening = k̄_n Ā, in tension and in compression, well below failure.

    B moves along n0 to +0.3 δ* and back to -0.3 δ*; at every sample F_A . n0 / δ is compared with
    k̄_n Ā (δ from the positions at the start of the step). While intact the bond is the pair's only
    interaction, so the compressive side must show k̄_n Ā too (no contact spring in parallel).
    """
    name = "bond-tension-stiffness"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["tensile_opening"])
    rig.drive(0, velocity=inc / DT * NORMAL)
    up = rig.run(300, every=25)
    rig.drive(0, velocity=-inc / DT * NORMAL)
    down = rig.run(600, every=25)
    checks = []
    for label, rec, keep in (("tension", up, slice(None)), ("compression", down, slice(14, None))):
        g = rig.geometry(rec, 0)
        f, m = rig.reaction(rec, 0)
        f, m, n, opening = f[keep], m[keep], g["n"][keep], g["opening"][keep]
        normal = np.einsum("ij,ij->i", f, n)
        checks.append(check_close(name, f"normal force / opening ({label}) [N/m], worst sample",
                                  MORTAR["kn_area"], MORTAR["kn_area"] * (1 + _max_rel(normal / opening,
                                                                                         MORTAR["kn_area"])),
                                  1e-6))
        side = np.linalg.norm(f - normal[:, None] * n, axis=1) / np.abs(normal)
        checks.append(check_below(name, f"|F_A off the normal| / |F_n| ({label})", 1e-9, side.max()))
        checks.append(check_below(name, f"|bond moment on A| / (|F_n| R) ({label})", 1e-9,
                                  np.max(np.linalg.norm(m, axis=1) / (np.abs(normal) * RADIUS))))
    checks.append(check_true(name, "bond still intact", rig.status(0) == STATUS_INTACT, rig.status(0)))
    checks.append(check_close(name, "crack events", 0.0, len(rig.events(0)["bond"]), 0.0))
    return checks


def case_bond_shear_stiffness(device: str = "cpu") -> list[Check]:
    """Shear force per sliding = k̄_s Ā, at up to 10 % of the shear failure sliding.

    B slides along t0; the shear force (incremental) after a step matches B's displacement after it.
    The reaction's torque on A must be the lever of that force about A's centre only (no moment).
    """
    name = "bond-shear-stiffness"
    rig = _Rig(device, 1)
    inc = 0.1 * MORTAR["shear_sliding"] / 300.0
    rig.drive(0, velocity=inc / DT * TANGENT)
    rec = rig.run(300, every=25)
    f, m = rig.reaction(rec, 0)
    sliding = rig.displacement_after(rec, 0) @ TANGENT
    shear = f @ TANGENT  # A is dragged along with B: + k_s A s t0
    worst = _max_rel(shear / sliding, MORTAR["ks_area"])
    return [
        check_close(name, "shear force / sliding [N/m], worst sample", MORTAR["ks_area"],
                    MORTAR["ks_area"] * (1 + worst), 1e-6),
        check_below(name, "|bond moment on A| / (|F_s| R) (torque on A is the lever of F_s)", 1e-6,
                    np.max(np.linalg.norm(m, axis=1) / (np.abs(shear) * RADIUS))),
        check_true(name, "bond still intact", rig.status(0) == STATUS_INTACT, rig.status(0)),
    ]


def case_bond_bending_stiffness(device: str = "cpu") -> list[Check]:
    """Bending moment per relative rotation = k̄_n Ī, at up to 30 % of the bending failure rotation.

    B spins about b0 (perpendicular to the bond axis), A stays fixed. B's spin also slides the contact
    point (by R θ), so A feels a shear force; its lever (c - x_A) x F_A is subtracted from A's torque.
    """
    name = "bond-bending-stiffness"
    rig = _Rig(device, 1)
    inc = 0.3 * MORTAR["bending_rotation"] / 300.0
    rig.drive(0, spin=inc / DT * BINORMAL)
    rec = rig.run(300, every=25)
    _, m = rig.reaction(rec, 0)
    theta = (rec.step + 1) * inc
    bending = m @ BINORMAL  # the bond resists B's rotation: -k_n I theta b0 on B, + on A
    off_axis = np.linalg.norm(m - bending[:, None] * BINORMAL, axis=1) / np.abs(bending)
    return [
        check_close(name, "bending moment / rotation [N m/rad], worst sample", MORTAR["kn_inertia"],
                    MORTAR["kn_inertia"] * (1 + _max_rel(bending / theta, MORTAR["kn_inertia"])), 1e-6),
        check_below(name, "|moment off the bending axis| / |M_b|", 1e-9, off_axis.max()),
        check_true(name, "bond still intact", rig.status(0) == STATUS_INTACT, rig.status(0)),
    ]


def case_bond_twist_stiffness(device: str = "cpu") -> list[Check]:
    """Twisting moment per relative rotation = k̄_s J̄, at up to 30 % of the twisting failure rotation.

    B spins about the bond axis n0 (no sliding at the contact point, no force).
    """
    name = "bond-twist-stiffness"
    rig = _Rig(device, 1)
    inc = 0.3 * MORTAR["twist_rotation"] / 300.0
    rig.drive(0, spin=inc / DT * NORMAL)
    rec = rig.run(300, every=25)
    f, m = rig.reaction(rec, 0)
    theta = (rec.step + 1) * inc
    twist = m @ NORMAL
    off_axis = np.linalg.norm(m - twist[:, None] * NORMAL, axis=1) / np.abs(twist)
    return [
        check_close(name, "twisting moment / rotation [N m/rad], worst sample", MORTAR["ks_polar"],
                    MORTAR["ks_polar"] * (1 + _max_rel(twist / theta, MORTAR["ks_polar"])), 1e-6),
        check_below(name, "|moment off the bond axis| / |M_t|", 1e-9, off_axis.max()),
        check_below(name, "|F_A| R / |M_t| (twisting exerts no force)", 1e-9,
                    np.max(np.linalg.norm(f, axis=1) * RADIUS / np.abs(twist))),
        check_true(name, "bond still intact", rig.status(0) == STATUS_INTACT, rig.status(0)),
    ]


# ------------------------------------------------------------------------------------------- breaks
def _run_to_failure(rig: _Rig, steps: int, after: int = 100) -> None:
    """Run ``steps`` (past the expected failure), then ``after`` more steps (no second event may come)."""
    rig.run(steps + after, every=steps + after)


def case_bond_tension_break(device: str = "cpu") -> list[Check]:
    """Tensile failure at δ* = σ̄_t / k̄_n (within one loading step), mode 0, one event, MORTAR, residual.

    The event step k gives the opening at failure k Δ (positions at the start of the step); the bond's
    recorded δ_p must be that opening.
    """
    name = "bond-tension-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["tensile_opening"])
    rig.drive(0, velocity=inc / DT * NORMAL)
    _run_to_failure(rig, 1050)
    checks, e = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    opening = int(e["step"]) * inc
    delta_p = float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]])
    sigma = MORTAR["kn"] * opening
    checks += [
        _check_within_step(name, "opening at failure [m] vs δ* = σ_t / k_n", MORTAR["tensile_opening"],
                           opening, inc),
        check_close(name, "recorded δ_p [m] = opening at the failure step", opening, delta_p, 1e-9),
        check_close(name, "event σ_max [Pa] = k_n δ", sigma, e["sigma_max"], 1e-9),
        check_close(name, "event shear strength [Pa] = c - k_n δ tan φ", max(
            MORTAR["cohesion"] - sigma * MORTAR["tan_friction"], 0.0), e["shear_strength"], 1e-9),
        check_true(name, "mortar bond enters the residual state", rig.status(0) == STATUS_RESIDUAL,
                   rig.status(0)),
    ]
    return checks


def case_bond_compression_break(device: str = "cpu") -> list[Check]:
    """Compressive failure at closing σ̄_c / k̄_n (within one loading step), mode 1, one event, broken."""
    name = "bond-compression-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["compressive_closing"])
    rig.drive(0, velocity=-inc / DT * NORMAL)
    _run_to_failure(rig, 1050)
    checks, e = _event_checks(name, rig, 0, MODE_COMPRESSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    closing = int(e["step"]) * inc
    sigma = MORTAR["kn"] * closing
    checks += [
        _check_within_step(name, "closing at failure [m] vs σ_c / k_n", MORTAR["compressive_closing"],
                           closing, inc),
        check_close(name, "event σ_min [Pa] = k_n closing", sigma, e["sigma_min"], 1e-9),
        check_close(name, "event shear strength [Pa] = c + k_n closing tan φ",
                    MORTAR["cohesion"] + sigma * MORTAR["tan_friction"], e["shear_strength"], 1e-9),
        check_true(name, "bond broken (no residual state after compression)", rig.status(0) == STATUS_BROKEN,
                   rig.status(0)),
    ]
    return checks


def case_bond_bending_break(device: str = "cpu") -> list[Check]:
    """Bending failure at θ* = σ̄_t / (k̄_n R̄) (within one loading step), mode 0 (tension side), one event.

    B spins about b0. The rotation after the event step is (k + 1) Δθ. After the failure (a tensile
    failure of a mortar bond: residual state) the reaction on A must stay finite.
    """
    name = "bond-bending-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["bending_rotation"])
    rig.drive(0, spin=inc / DT * BINORMAL)
    rig.run(1050, every=1050)
    after = rig.run(20)
    checks, e = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    theta = (int(e["step"]) + 1) * inc
    checks += [
        _check_within_step(name, "rotation at failure [rad] vs θ* = σ_t / (k_n R)",
                           MORTAR["bending_rotation"], theta, inc),
        check_close(name, "event σ_max [Pa] = k_n R θ", MORTAR["kn"] * RADIUS * theta, e["sigma_max"], 1e-9),
        check_close(name, "event shear strength [Pa] = c (σ = 0)", MORTAR["cohesion"], e["shear_strength"],
                    1e-9),
        check_true(name, "reaction on A finite after the failure (residual state)",
                   bool(np.all(np.isfinite(after.force)) and np.all(np.isfinite(after.torque)))),
    ]
    return checks


def case_bond_twist_break(device: str = "cpu") -> list[Check]:
    """Twisting failure at θ* = c / (k̄_s R̄) (τ_max = |M_t| R̄ / J̄ reaches c at σ̄ = 0), within one
    loading step; a shear failure (mode 2), one event, bond broken."""
    name = "bond-twist-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["twist_rotation"])
    rig.drive(0, spin=inc / DT * NORMAL)
    _run_to_failure(rig, 1050)
    checks, e = _event_checks(name, rig, 0, MODE_SHEAR, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    theta = (int(e["step"]) + 1) * inc
    checks += [
        _check_within_step(name, "rotation at failure [rad] vs c / (k_s R)", MORTAR["twist_rotation"],
                           theta, inc),
        check_close(name, "event τ_max [Pa] = k_s R θ", MORTAR["ks"] * RADIUS * theta, e["tau_max"], 1e-9),
        check_close(name, "event shear strength [Pa] = c (σ = 0)", MORTAR["cohesion"], e["shear_strength"],
                    1e-9),
        check_true(name, "bond broken (no residual state after shear)", rig.status(0) == STATUS_BROKEN,
                   rig.status(0)),
    ]
    return checks


# ----------------------------------------------------------------------------------- Mohr-Coulomb
#: Mean normal stresses of the shear-break levels [Pa], compression positive (one tensile, three compressive).
MC_LEVELS = (-2.0e6, 4.0e6, 10.0e6, 16.0e6)


def case_bond_shear_break_mc(device: str = "cpu") -> list[Check]:
    """Shear failure under four normal stresses lies on τ̄ = c + σ̄ tan 35° (fit slope and intercept, 0.5 %).

    One pair per level: B is first moved along n0 to the opening -σ̄ / k̄_n (100 steps), then slid along
    t0 so that the expected failure comes after ~1500 steps. σ̄ and τ at failure are measured from the
    reaction on A at the event step: σ̄ = -(F_A . n) / Ā, τ = |F_A - (F_A . n) n| / Ā (the sliding also
    opens the pair a little, y² / 2L, which the measured σ̄ includes).
    """
    name = "bond-shear-break-mc"
    rig = _Rig(device, len(MC_LEVELS))
    preload, shear_steps = 100, 1500.37
    ks, tan_phi, c, area = MORTAR["ks"], MORTAR["tan_friction"], MORTAR["cohesion"], MORTAR["area"]
    slide_inc = []
    for p, sigma in enumerate(MC_LEVELS):
        rig.drive(p, velocity=(-sigma / MORTAR["kn"]) / (preload * DT) * NORMAL)
        slide_inc.append((c + sigma * tan_phi) / ks / shear_steps)
    rig.run(preload, every=preload)
    for p in range(len(MC_LEVELS)):
        rig.drive(p, velocity=slide_inc[p] / DT * TANGENT)
    rig.run(1450, every=50)
    rec = rig.run(100)
    rig.run(100, every=100)
    checks = []
    sig, tau = [], []
    for p, level in enumerate(MC_LEVELS):
        ev = rig.events(p)
        label = f"σ = {level / 1e6:+.0f} MPa"
        checks.append(check_close(name, f"crack events ({label})", 1.0, len(ev["bond"]), 0.0))
        if len(ev["bond"]) == 0:
            return checks
        mode = int(ev["mode"][0])
        checks.append(check_true(name, f"failure mode 2 (shear) ({label})", mode == MODE_SHEAR, mode))
        row = np.flatnonzero(rec.step == ev["step"][0])
        if len(row) == 0:
            checks.append(check_true(name, f"failure inside the recorded window ({label})", False))
            return checks
        f, _ = rig.reaction(rec, p)
        n = rig.geometry(rec, p)["n"]
        fa, nk = f[row[0]], n[row[0]]
        fn = float(fa @ nk)
        sig.append(-fn / area)
        tau.append(float(np.linalg.norm(fa - fn * nk)) / area)
        strength = c + sig[-1] * tan_phi
        checks.append(_check_within_step(name, f"τ at failure [Pa] vs c + σ tan φ ({label})", strength,
                                         tau[-1], ks * slide_inc[p]))
    slope, intercept = np.polyfit(np.asarray(sig), np.asarray(tau), 1)
    checks += [
        check_close(name, "fitted slope tan φ", tan_phi, slope, 5e-3),
        check_close(name, "fitted intercept c [Pa]", c, intercept, 5e-3),
    ]
    return checks


# -------------------------------------------------------------------------------------------------- ITZ
def case_itz_reduction(device: str = "cpu") -> list[Check]:
    """An ITZ bond: stiffness ξ x and strengths λ x the mortar bond's (MODEL.md §3).

    Eight pairs, mortar and ITZ side by side (classes passed to install_bonds): tension, compression and
    twist to failure (each expected after ~1000 steps), and a slow slide for the shear stiffness.
    Stiffness ratios (k_n from the tension pairs' force, k_s from the sliding pairs' force, k_s J from the
    twist pairs' moment, all at small displacement) must be ξ to 1e-6; strengths measured as
    (measured stiffness) x (displacement at the failure step) must be λ σ within one loading step, and
    their ratios λ within one step.
    """
    name = "itz-reduction"
    tests = ("tension", "compression", "twist", "shear")
    classes = [cls for _ in tests for cls in (ContactClass.MORTAR, ContactClass.ITZ)]
    rig = _Rig(device, len(classes), classes=[int(c) for c in classes])
    xi = BOND.itz_stiffness_factor
    lam = BOND.itz_strength_factor
    inc = {
        "tension": _fail_increment(MORTAR["tensile_opening"]),
        "compression": _fail_increment(MORTAR["compressive_closing"]),
        "twist": _fail_increment(MORTAR["twist_rotation"]),
        "shear": 0.05 * ITZ["shear_sliding"] / 1100.0,
    }
    for t, test in enumerate(tests):
        for p in (2 * t, 2 * t + 1):
            if test == "tension":
                rig.drive(p, velocity=inc[test] / DT * NORMAL)
            elif test == "compression":
                rig.drive(p, velocity=-inc[test] / DT * NORMAL)
            elif test == "twist":
                rig.drive(p, spin=inc[test] / DT * NORMAL)
            else:
                rig.drive(p, velocity=inc[test] / DT * TANGENT)
    early = rig.run(200, every=100)
    rig.run(900, every=900)
    late = rig.run(100)
    rig.run(50, every=50)

    def stiffness(p: int) -> float:
        """Measured stiffness of pair p from its last early sample (per unit area or polar inertia)."""
        test = tests[p // 2]
        f, m = rig.reaction(early, p)
        if test in ("tension", "compression"):
            return float(f[-1] @ rig.geometry(early, p)["n"][-1] / rig.geometry(early, p)["opening"][-1]) \
                / MORTAR["area"]
        if test == "twist":
            return float(m[-1] @ NORMAL / ((early.step[-1] + 1) * inc[test])) / MORTAR["polar"]
        return float(f[-1] @ TANGENT / (rig.displacement_after(early, p)[-1] @ TANGENT)) / MORTAR["area"]

    checks = []
    expected_k = {"tension": "kn", "compression": "kn", "twist": "ks", "shear": "ks"}
    for t, test in enumerate(tests):
        km, ki = stiffness(2 * t), stiffness(2 * t + 1)
        key = expected_k[test]
        what = {"tension": "k_n (tension)", "compression": "k_n (compression)", "twist": "k_s J (twist)",
                "shear": "k_s (sliding)"}[test]
        checks.append(check_close(name, f"mortar {what} [Pa/m] vs closed form", MORTAR[key], km, 1e-6))
        checks.append(check_close(name, f"ITZ / mortar {what} = ξ", xi, ki / km, 1e-6))
        if test == "shear":
            continue
        strength_key = {"tension": "tensile_strength", "compression": "compressive_strength",
                        "twist": "cohesion"}[test]
        measured = []
        for p, cf, cls in ((2 * t, MORTAR, ContactClass.MORTAR), (2 * t + 1, ITZ, ContactClass.ITZ)):
            ev = rig.events(p)
            label = f"{cls.name} {test}"
            checks.append(check_close(name, f"crack events ({label})", 1.0, len(ev["bond"]), 0.0))
            if len(ev["bond"]) == 0:
                return checks
            mode = int(ev["mode"][0])
            want = MODE_SHEAR if test == "twist" else (MODE_TENSION if test == "tension" else MODE_COMPRESSION)
            checks.append(check_true(name, f"failure mode {want} ({label})", mode == want, mode))
            cls_got = int(ev["contact_class"][0])
            checks.append(check_true(name, f"event class {int(cls)} ({label})", cls_got == int(cls), cls_got))
            k = int(ev["step"][0])
            k_measured = stiffness(p)
            if test == "twist":
                strength = k_measured * RADIUS * (k + 1) * inc[test]  # τ = k_s R θ
                step = k_measured * RADIUS * inc[test]
            else:
                strength = k_measured * k * inc[test]  # σ = k_n δ
                step = k_measured * inc[test]
            checks.append(_check_within_step(name, f"measured strength [Pa] ({label}) vs closed form",
                                             cf[strength_key], strength, step))
            measured.append((strength, step))
        (sm, dm), (si, di) = measured
        ratio = si / sm
        checks.append(Check(name, f"ITZ / mortar {strength_key.replace('_', ' ')} = λ", lam, ratio,
                            abs(ratio - lam) / lam, dm / sm + di / si, abs(ratio - lam) / lam <= dm / sm + di / si))
    statuses = rig.state.bond_status.numpy()[rig.bond]
    checks.append(check_true(name, "ITZ bond broken after tensile failure (no residual state)",
                             int(statuses[1]) == STATUS_BROKEN, int(statuses[1])))
    del late
    return checks


# ------------------------------------------------------------------------------------------- residual
def _open_past_failure(rig: _Rig, increments: float = 100.37):
    """Drive pair 0 open so that it fails in tension after ~100 steps; returns the increment Δ [m/step]."""
    inc = MORTAR["tensile_opening"] / increments
    rig.drive(0, velocity=inc / DT * NORMAL)
    return inc


def case_residual_softening(device: str = "cpu") -> list[Check]:
    """After tensile failure the normal force follows Ā σ̄_t (δ / δ_p)^(-0.7) (Eq. 8) up to ~20 δ_p.

    The bond fails after ~100 steps of Δ = δ* / 100.37; from 1.2 δ_p on the opening rate is raised ten-fold
    to reach 20 δ_p. δ_p is the state's ``bond_opening_at_failure``; the force is F_A . n at the start-of-
    step opening δ (every step a new maximum).
    """
    name = "residual-softening"
    rig = _Rig(device, 1)
    inc = _open_past_failure(rig)
    first = rig.run(120)
    rig.drive(0, velocity=10.0 * inc / DT * NORMAL)
    second = rig.run(200, every=5)
    delta_p = float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]])
    ev = rig.events(0)
    checks = [check_close(name, "crack events", 1.0, len(ev["bond"]), 0.0)]
    if len(ev["bond"]) == 0:
        return checks
    k = int(ev["step"][0])
    checks.append(check_close(name, "δ_p [m] = opening at the failure step", k * inc, delta_p, 1e-9))
    checks.append(check_true(name, "mortar bond in the residual state", rig.status(0) == STATUS_RESIDUAL,
                             rig.status(0)))
    openings, forces, at_max = [], [], []
    for rec in (first, second):
        g = rig.geometry(rec, 0)
        f, _ = rig.reaction(rec, 0)
        keep = rec.step > k
        openings.append(g["opening"][keep])
        forces.append(np.einsum("ij,ij->i", f, g["n"])[keep])
        at_max.append(rec.bond["force_at_max"][keep, rig.bond[0]])
    opening, force, at_max = map(np.concatenate, (openings, forces, at_max))
    expected = MORTAR["area"] * MORTAR["tensile_strength"] * (opening / delta_p) ** (-BOND.residual_exponent)
    checks += [
        check_close(name, "largest opening reached / δ_p (samples up to ~20 δ_p)", 20.0, opening.max() / delta_p,
                    0.05),
        check_close(name, "residual force / (A σ_t (δ/δ_p)^-0.7), worst sample", 1.0,
                    1.0 + _max_rel(force, expected), 1e-6),
        check_close(name, "recorded F_im / residual force, worst sample", 1.0, 1.0 + _max_rel(at_max, force),
                    1e-9),
    ]
    for ratio, key in ((2.0, "residual_force_2"), (10.0, "residual_force_10")):
        got = float(np.interp(ratio, opening / delta_p, force))
        checks.append(check_close(name, f"residual force at {ratio:g} δ_p [N] (interpolated) vs MODEL.md §10",
                                  MORTAR[key], got, 1e-3))
    return checks


def case_residual_unload_reload(device: str = "cpu") -> list[Check]:
    """Residual bond: open to ~5 δ_p, partly close (force 0), reopen (0 until δ_max, then the power law
    with the same δ_p), close into compression (linear contact k_n^i U_n, no bond force in parallel)."""
    name = "residual-unload-reload"
    rig = _Rig(device, 1)
    inc = _open_past_failure(rig)
    v = inc / DT * NORMAL
    phases = []
    for label, velocity, steps in (("open", v, 500), ("partly close", -v, 300), ("reopen", v, 600),
                                   ("close into compression", -3.0 * v, 330)):
        rig.drive(0, velocity=velocity)
        phases.append((label, rig.run(steps)))
    ev = rig.events(0)
    checks = [check_close(name, "crack events (one failure, none after)", 1.0, len(ev["bond"]), 0.0)]
    if len(ev["bond"]) == 0:
        return checks
    k = int(ev["step"][0])
    delta_p = k * inc
    area_st = MORTAR["area"] * MORTAR["tensile_strength"]
    exponent = BOND.residual_exponent
    kc = MORTAR["contact_kn"]
    delta_max = 0.0
    zero_err, law_err, contact_err = 0.0, 0.0, 0.0
    counts = {"zero": 0, "law": 0, "contact": 0}
    for label, rec in phases:
        g = rig.geometry(rec, 0)
        f, _ = rig.reaction(rec, 0)
        fn = np.einsum("ij,ij->i", f, g["n"])
        for s, d, u, force in zip(rec.step, g["opening"], g["overlap"], fn, strict=True):
            if s <= k:
                continue
            if d >= delta_max * (1 + 1e-9):
                delta_max = d
                zero_err = zero_err  # new maximum: the power law
                law_err = max(law_err, abs(force - area_st * (d / delta_p) ** -exponent)
                              / (area_st * (d / delta_p) ** -exponent))
                counts["law"] += 1
            elif 0.0 <= d < delta_max * (1 - 1e-9):
                zero_err = max(zero_err, abs(force) / area_st)
                counts["zero"] += 1
            elif d < 0.0 and u > 0.0:
                contact_err = max(contact_err, abs(force + kc * u) / (kc * u))  # compression: F_n = -k U_n
                counts["contact"] += 1
        del label
    checks += [
        check_close(name, "δ_p [m] (state) = opening at the failure step", delta_p,
                    float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]]), 1e-9),
        check_below(name, f"|F_n| / (A σ_t) while 0 <= δ < δ_max ({counts['zero']} steps)", 1e-12, zero_err),
        check_below(name, f"power-law force rel. error at new maxima ({counts['law']} steps)", 1e-6, law_err),
        check_below(name, f"compression: |F_n + k_n^i U_n| / (k_n^i U_n) ({counts['contact']} steps)", 1e-6,
                    contact_err),
        check_true(name, "all branches visited (>= 50 steps each)", min(counts.values()) >= 50,
                   min(counts.values())),
        check_close(name, "δ_max [m] (state) = largest opening", delta_max,
                    float(rig.state.bond_opening_max.numpy()[rig.bond[0]]), 1e-9),
        check_true(name, "bond still residual", rig.status(0) == STATUS_RESIDUAL, rig.status(0)),
    ]
    return checks


def case_residual_shear_cap(device: str = "cpu") -> list[Check]:
    """Residual bond: shear force capped at (τ̄ / σ̄_t) |F̄_n^im| with τ̄ = c (Eq. 9-10, [choice]).

    Open to ~3 δ_p, hold the opening, slide B along t0 to twice the sliding at which k_s A s reaches the
    cap. Below the cap the shear is the elastic k_s A s; above it |F_s| = (c / σ_t) |F_im|, F_im the
    state's force at maximum opening after the same step (the sliding opens the pair slightly, so F_im
    creeps down) and F_im = A σ_t (δ_max / δ_p)^-0.7.
    """
    name = "residual-shear-cap"
    rig = _Rig(device, 1)
    inc = _open_past_failure(rig)
    rig.run(300, every=50)
    delta = float(rig.state.bond_opening_max.numpy()[rig.bond[0]])
    delta_p = float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]])
    ratio = MORTAR["cohesion"] / MORTAR["tensile_strength"]
    cap0 = ratio * MORTAR["area"] * MORTAR["tensile_strength"] * (delta / delta_p) ** -BOND.residual_exponent
    sliding_to_cap = cap0 / MORTAR["ks_area"]
    slide = sliding_to_cap / 200.37
    start = rig.state.body_q.numpy()[rig.ib[0]].copy()
    rig.drive(0, velocity=slide / DT * TANGENT)
    rec = rig.run(400)
    g = rig.geometry(rec, 0)
    f, _ = rig.reaction(rec, 0)
    fn = np.einsum("ij,ij->i", f, g["n"])
    fs = np.linalg.norm(f - fn[:, None] * g["n"], axis=1)
    s = (rec.x[:, rig.ib[0]] - start + slide * TANGENT) @ TANGENT  # sliding after each step
    f_im = rec.bond["force_at_max"][:, rig.bond[0]]
    d_max = rec.bond["opening_max"][:, rig.bond[0]]
    cap = ratio * np.abs(f_im)
    elastic = MORTAR["ks_area"] * s
    below = elastic < 0.99 * cap
    above = elastic > 1.01 * cap
    law = MORTAR["area"] * MORTAR["tensile_strength"] * (d_max / delta_p) ** -BOND.residual_exponent
    ev = rig.events(0)
    return [
        check_close(name, "crack events (the tensile failure only)", 1.0, len(ev["bond"]), 0.0),
        check_true(name, "bond in the residual state while sliding", bool(np.all(rec.bond["status"][:, rig.bond[0]]
                                                                               == STATUS_RESIDUAL))),
        check_true(name, "steps below and above the cap (>= 100 each)", below.sum() >= 100 and above.sum() >= 100,
                   min(below.sum(), above.sum())),
        check_below(name, "below the cap: |F_s - k_s A s| / (k_s A s), worst step", 1e-6,
                    np.max(np.abs(fs[below] - elastic[below]) / elastic[below])),
        check_below(name, "above the cap: |F_s - (c/σ_t) |F_im|| / cap, worst step", 1e-6,
                    np.max(np.abs(fs[above] - cap[above]) / cap[above])),
        check_below(name, "F_im vs A σ_t (δ_max/δ_p)^-0.7, worst step", 1e-9, _max_rel(f_im, law)),
        check_below(name, "normal force vs A σ_t (δ/δ_p)^-0.7 while sliding opens the pair, worst step", 1e-6,
                    _max_rel(fn, MORTAR["area"] * MORTAR["tensile_strength"]
                             * (g["opening"] / delta_p) ** -BOND.residual_exponent)),
    ]


BOND_CASES = {
    "bond-tension-stiffness": case_bond_tension_stiffness,
    "bond-shear-stiffness": case_bond_shear_stiffness,
    "bond-bending-stiffness": case_bond_bending_stiffness,
    "bond-twist-stiffness": case_bond_twist_stiffness,
    "bond-tension-break": case_bond_tension_break,
    "bond-compression-break": case_bond_compression_break,
    "bond-bending-break": case_bond_bending_break,
    "bond-twist-break": case_bond_twist_break,
    "bond-shear-break-mc": case_bond_shear_break_mc,
    "itz-reduction": case_itz_reduction,
    "residual-softening": case_residual_softening,
    "residual-unload-reload": case_residual_unload_reload,
    "residual-shear-cap": case_residual_shear_cap,
}
