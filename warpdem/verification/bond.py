"""Verification cases of the modified parallel bond (MPB, docs/spec.md §3-4, §10): two balls and closed forms.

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
#: Closed forms of one mortar-mortar and one ITZ bond of the rig (docs/spec.md §10).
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
#: Relative tolerance of an engine quantity against the same quantity from the prescribed motion (k Δ):
#: summing ~1e3 float64 increments onto a coordinate of ~0.03 m rounds at ~1e-15 m, ~3e-9 of δ*.
KINEMATIC = 1.0e-7

MODE_TENSION, MODE_COMPRESSION, MODE_SHEAR = 0, 1, 2
STATUS_INTACT, STATUS_RESIDUAL, STATUS_BROKEN = 0, 1, 2


# ------------------------------------------------------------------------------------------------ rig
@dataclasses.dataclass
class _Record:
    """Per-step samples of a rig run: step index, positions at the start of the step, reactions after it,
    and the bond state after it (numpy, stacked over the recorded steps)."""

    step: np.ndarray  # (m,)
    x: np.ndarray  # (m, bodies, 3) positions at the start of the step [m]
    v: np.ndarray  # (m, bodies, 3) prescribed velocities during the step [m/s]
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
            b = builder.add_sphere(
                xa + 2.0 * RADIUS * NORMAL, RADIUS, mat, kinematic=True, phase=Phase.MORTAR
            )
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
        rows: dict[str, list] = {"step": [], "x": [], "v": [], "force": [], "torque": []}
        bond_names = (
            "bond_status",
            "bond_shear",
            "bond_bending",
            "bond_twisting",
            "bond_opening_max",
            "bond_opening_at_failure",
            "bond_force_at_max",
        )
        bond_rows: dict[str, list] = {name: [] for name in bond_names}
        for _ in range(steps // every):
            if every > 1:
                solver.advance(s, every - 1)
            rows["step"].append(s.step)
            rows["x"].append(s.body_q.numpy().copy())
            rows["v"].append(s.body_v.numpy().copy())
            solver.advance(s, 1)
            rows["force"].append(s.body_force.numpy().copy())
            rows["torque"].append(s.body_torque.numpy().copy())
            for name in bond_names:
                bond_rows[name].append(getattr(s, name).numpy().copy())
        return _Record(
            np.asarray(rows["step"]),
            np.asarray(rows["x"]),
            np.asarray(rows["v"]),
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
        b = self.ib[pair]
        return rec.x[:, b] + rec.v[:, b] * DT - self.x0[b]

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


MODES = "0 tension, 1 compression, 2 shear"
STATUSES = "0 intact, 1 residual, 2 broken"


def _check_status(case: str, rig: _Rig, pair: int, expected: int, what: str) -> Check:
    """The bond's status now is ``expected`` (``what`` says why)."""
    return check_close(case, f"bond status ({STATUSES}): {what}", expected, rig.status(pair), 0.0)


def _event_checks(case: str, rig: _Rig, pair: int, mode: int, cf: dict, cls: ContactClass, label: str = ""):
    """Checks on the crack events of ``pair``: exactly one, its mode, class and strengths.

    Returns (checks, the event as a dict of scalars, or None if there was none).
    """
    ev = rig.events(pair)
    count = len(ev["bond"])
    tag = f" ({label})" if label else ""
    checks = [check_close(case, f"crack events of the bond{tag}", 1.0, count, 0.0)]
    if count == 0:
        return checks, None
    e = {k: v[0] for k, v in ev.items()}
    checks += [
        check_close(case, f"failure mode ({MODES}){tag}", mode, int(e["mode"]), 0.0),
        check_close(
            case,
            f"event contact class ({int(cls)} = {cls.name}){tag}",
            int(cls),
            int(e["contact_class"]),
            0.0,
        ),
        check_close(case, f"event tensile strength [Pa]{tag}", cf["tensile_strength"], e["tensile"], 1e-12),
        check_close(
            case, f"event compressive strength [Pa]{tag}", cf["compressive_strength"], e["compressive"], 1e-12
        ),
    ]
    return checks, e


def _fail_increment(threshold: float, steps: float = 1000.37) -> float:
    """A loading increment that reaches ``threshold`` after ``steps`` steps (not on a step boundary)."""
    return threshold / steps


# --------------------------------------------------------------------------------------- stiffness
def case_bond_tension_stiffness(device: str = "cpu") -> list[Check]:
    """Normal force per opening = k̄_n Ā, in tension and in compression, well below failure.

    B moves along n0 to +0.3 δ* and back to -0.3 δ*; at every sample F_A . n / δ is compared with
    k̄_n Ā (δ from the positions at the start of the step). While intact the bond is the pair's only
    interaction, so the compressive side must show k̄_n Ā too (no contact spring in parallel). The force
    on A must lie along the bond axis, with no moment.
    """
    name = "bond-tension-stiffness"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["tensile_opening"])
    rig.drive(0, velocity=inc / DT * NORMAL)
    up = rig.run(300, every=25)
    rig.drive(0, velocity=-inc / DT * NORMAL)
    down = rig.run(600, every=25)
    g = {k: np.concatenate([rig.geometry(up, 0)[k], rig.geometry(down, 0)[k]]) for k in ("n", "opening")}
    f, m = (np.concatenate(x) for x in zip(rig.reaction(up, 0), rig.reaction(down, 0), strict=True))
    normal = np.einsum("ij,ij->i", f, g["n"])  # tension positive: A is pulled towards B
    side = np.linalg.norm(f - normal[:, None] * g["n"], axis=1) / np.abs(normal)
    moment = np.linalg.norm(m, axis=1) / (np.abs(normal) * RADIUS)
    checks = []
    for label, keep in (("tension", g["opening"] > 0.0), ("compression", g["opening"] < 0.0)):
        worst = _max_rel(normal[keep] / g["opening"][keep], MORTAR["kn_area"])
        checks += [
            check_close(
                name,
                f"F_n / δ [N/m] ({label}, worst of {keep.sum()} samples)",
                MORTAR["kn_area"],
                MORTAR["kn_area"] * (1.0 + worst),
                1e-6,
            ),
            check_below(name, f"|F_A off the bond axis| / |F_n| ({label})", 1e-9, side[keep].max()),
            check_below(name, f"|bond moment on A| / (|F_n| R) ({label})", 1e-9, moment[keep].max()),
        ]
    checks += [
        _check_status(name, rig, 0, STATUS_INTACT, "well below failure"),
        check_close(name, "crack events", 0.0, len(rig.events(0)["bond"]), 0.0),
    ]
    return checks


def case_bond_shear_stiffness(device: str = "cpu") -> list[Check]:
    """Shear force per sliding = k̄_s Ā, up to 10 % of the shear failure sliding.

    B slides along t0; the (incremental) shear force after a step matches B's displacement after it. The
    sliding tilts the bond axis by s / L (< 1e-4 rad here), so F_A . t0 differs from |F_s| by < 1e-8.
    The torque on A must be the lever of that force about A's centre only (no bond moment).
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
        check_close(
            name,
            f"F_s / sliding [N/m] (worst of {len(shear)} samples)",
            MORTAR["ks_area"],
            MORTAR["ks_area"] * (1.0 + worst),
            1e-6,
        ),
        check_below(
            name,
            "|bond moment on A| / (|F_s| R) (A's torque is the lever of F_s)",
            1e-9,
            np.max(np.linalg.norm(m, axis=1) / (np.abs(shear) * RADIUS)),
        ),
        _check_status(name, rig, 0, STATUS_INTACT, "well below failure"),
    ]


def case_bond_bending_stiffness(device: str = "cpu") -> list[Check]:
    """Bending moment per relative rotation = k̄_n Ī, up to 30 % of the bending failure rotation.

    B spins about b0 (perpendicular to the bond axis), A stays fixed; the rotation after the step with
    index k is (k + 1) Δθ. B's spin also slides the contact point (by R θ), so A feels a shear force;
    its lever (c - x_A) x F_A is subtracted from A's torque.
    """
    name = "bond-bending-stiffness"
    rig = _Rig(device, 1)
    inc = 0.3 * MORTAR["bending_rotation"] / 300.0
    rig.drive(0, spin=inc / DT * BINORMAL)
    rec = rig.run(300, every=25)
    _, m = rig.reaction(rec, 0)
    theta = (rec.step + 1) * inc
    bending = m @ BINORMAL  # the bond resists B's rotation: -k_n I θ b0 on B, + k_n I θ b0 on A
    off_axis = np.linalg.norm(m - bending[:, None] * BINORMAL, axis=1) / np.abs(bending)
    worst = _max_rel(bending / theta, MORTAR["kn_inertia"])
    return [
        check_close(
            name,
            f"M_b / θ [N m/rad] (worst of {len(theta)} samples)",
            MORTAR["kn_inertia"],
            MORTAR["kn_inertia"] * (1.0 + worst),
            1e-6,
        ),
        check_below(name, "|moment on A off the bending axis| / |M_b|", 1e-9, off_axis.max()),
        _check_status(name, rig, 0, STATUS_INTACT, "well below failure"),
    ]


def case_bond_twist_stiffness(device: str = "cpu") -> list[Check]:
    """Twisting moment per relative rotation = k̄_s J̄, up to 30 % of the twisting failure rotation.

    B spins about the bond axis n0: no sliding at the contact point, so no force.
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
    worst = _max_rel(twist / theta, MORTAR["ks_polar"])
    return [
        check_close(
            name,
            f"M_t / θ [N m/rad] (worst of {len(theta)} samples)",
            MORTAR["ks_polar"],
            MORTAR["ks_polar"] * (1.0 + worst),
            1e-6,
        ),
        check_below(name, "|moment on A off the bond axis| / |M_t|", 1e-9, off_axis.max()),
        check_below(
            name,
            "|F_A| R / |M_t| (twisting exerts no force)",
            1e-9,
            np.max(np.linalg.norm(f, axis=1) * RADIUS / np.abs(twist)),
        ),
        _check_status(name, rig, 0, STATUS_INTACT, "well below failure"),
    ]


# ------------------------------------------------------------------------------------------- breaks
#: Steps run past an expected failure (no second event may come).
AFTER_FAILURE = 100


def case_bond_tension_break(device: str = "cpu") -> list[Check]:
    """Tensile failure at δ* = σ̄_t / k̄_n within one loading step; mode 0, one event, MORTAR, residual.

    Δ = δ* / 1000.37 per step; the event step k gives the opening at failure k Δ (the positions at the
    start of the step), which the bond must also have recorded as δ_p.
    """
    name = "bond-tension-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["tensile_opening"])
    rig.drive(0, velocity=inc / DT * NORMAL)
    rig.run(1050 + AFTER_FAILURE, every=1050 + AFTER_FAILURE)
    checks, e = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    opening = int(e["step"]) * inc
    delta_p = float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]])
    sigma = MORTAR["kn"] * opening
    tau = max(MORTAR["cohesion"] - sigma * MORTAR["tan_friction"], 0.0)
    return checks + [
        _check_within_step(
            name, "opening at failure [m] vs δ* = σ_t / k_n", MORTAR["tensile_opening"], opening, inc
        ),
        check_close(name, "recorded δ_p [m] vs the opening at the failure step", opening, delta_p, KINEMATIC),
        check_close(name, "event σ_max [Pa] vs k_n δ", sigma, e["sigma_max"], KINEMATIC),
        check_close(
            name, "event shear strength [Pa] vs c - k_n δ tan φ", tau, e["shear_strength"], KINEMATIC
        ),
        _check_status(name, rig, 0, STATUS_RESIDUAL, "a mortar bond failed in tension"),
    ]


def case_bond_compression_break(device: str = "cpu") -> list[Check]:
    """Compressive failure at closing σ̄_c / k̄_n within one loading step; mode 1, one event, broken."""
    name = "bond-compression-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["compressive_closing"])
    rig.drive(0, velocity=-inc / DT * NORMAL)
    rig.run(1050 + AFTER_FAILURE, every=1050 + AFTER_FAILURE)
    checks, e = _event_checks(name, rig, 0, MODE_COMPRESSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    closing = int(e["step"]) * inc
    sigma = MORTAR["kn"] * closing
    tau = MORTAR["cohesion"] + sigma * MORTAR["tan_friction"]
    return checks + [
        _check_within_step(
            name, "closing at failure [m] vs σ_c / k_n", MORTAR["compressive_closing"], closing, inc
        ),
        check_close(name, "event σ_min [Pa] vs k_n closing", sigma, e["sigma_min"], KINEMATIC),
        check_close(
            name, "event shear strength [Pa] vs c + k_n closing tan φ", tau, e["shear_strength"], KINEMATIC
        ),
        _check_status(name, rig, 0, STATUS_BROKEN, "no residual state after compression"),
    ]


def case_bond_bending_break(device: str = "cpu") -> list[Check]:
    """Bending failure at θ* = σ̄_t / (k̄_n R̄) within one loading step; mode 0 (tension side), one event.

    B spins about b0; the rotation after the event step k is (k + 1) Δθ. The pair does not open (δ = 0),
    yet the failure is tensile, so a mortar bond enters the residual state: the reaction on A must stay
    finite in the steps after it.
    """
    name = "bond-bending-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["bending_rotation"])
    rig.drive(0, spin=inc / DT * BINORMAL)
    rig.run(1050, every=1050)
    after = rig.run(AFTER_FAILURE, every=10)
    checks, e = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    theta = (int(e["step"]) + 1) * inc
    finite = bool(np.all(np.isfinite(after.force)) and np.all(np.isfinite(after.torque)))
    return checks + [
        _check_within_step(
            name, "rotation at failure [rad] vs θ* = σ_t / (k_n R)", MORTAR["bending_rotation"], theta, inc
        ),
        check_close(
            name, "event σ_max [Pa] vs k_n R θ", MORTAR["kn"] * RADIUS * theta, e["sigma_max"], KINEMATIC
        ),
        check_close(
            name, "event shear strength [Pa] vs c (σ = 0)", MORTAR["cohesion"], e["shear_strength"], KINEMATIC
        ),
        check_true(name, "reaction on A finite after the failure (residual state, δ_p = 0)", finite),
    ]


def case_bond_twist_break(device: str = "cpu") -> list[Check]:
    """Twisting failure at θ* = c / (k̄_s R̄) within one loading step (τ_max = |M_t| R̄ / J̄ reaches c at
    σ̄ = 0): a shear failure (mode 2), one event, bond broken."""
    name = "bond-twist-break"
    rig = _Rig(device, 1)
    inc = _fail_increment(MORTAR["twist_rotation"])
    rig.drive(0, spin=inc / DT * NORMAL)
    rig.run(1050 + AFTER_FAILURE, every=1050 + AFTER_FAILURE)
    checks, e = _event_checks(name, rig, 0, MODE_SHEAR, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    theta = (int(e["step"]) + 1) * inc
    return checks + [
        _check_within_step(
            name, "rotation at failure [rad] vs c / (k_s R)", MORTAR["twist_rotation"], theta, inc
        ),
        check_close(
            name, "event τ_max [Pa] vs k_s R θ", MORTAR["ks"] * RADIUS * theta, e["tau_max"], KINEMATIC
        ),
        check_close(
            name, "event shear strength [Pa] vs c (σ = 0)", MORTAR["cohesion"], e["shear_strength"], KINEMATIC
        ),
        _check_status(name, rig, 0, STATUS_BROKEN, "no residual state after shear"),
    ]


# ----------------------------------------------------------------------------------- Mohr-Coulomb
#: Mean normal stresses of the shear-break levels [Pa], compression positive: one tensile, three compressive.
MC_LEVELS = (-2.0e6, 4.0e6, 10.0e6, 16.0e6)


def case_bond_shear_break_mc(device: str = "cpu") -> list[Check]:
    """Shear failures under four normal stresses lie on τ̄ = c + σ̄ tan 35°: fitted slope and intercept
    within 0.5 %, and each failure within one loading step of the line.

    One pair per level: B first moves along n0 to the opening -σ̄ / k̄_n (100 steps), then slides along
    t0 at a rate that reaches the expected failure after ~1500 steps. σ̄ and τ at failure come from the
    reaction on A at the event step: σ̄ = -(F_A . n) / Ā, τ = |F_A - (F_A . n) n| / Ā (the sliding also
    opens the pair a little, s² / 2L, which the measured σ̄ includes).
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
    rig.run(AFTER_FAILURE, every=AFTER_FAILURE)
    checks, sig, tau = [], [], []
    for p, level in enumerate(MC_LEVELS):
        label = f"σ = {level / 1e6:+.0f} MPa"
        more, e = _event_checks(name, rig, p, MODE_SHEAR, MORTAR, ContactClass.MORTAR, label)
        checks += more
        if e is None:
            return checks
        row = np.flatnonzero(rec.step == e["step"])
        if len(row) == 0:
            return checks + [check_true(name, f"failure inside the recorded window ({label})", False)]
        f, _ = rig.reaction(rec, p)
        fa, n = f[row[0]], rig.geometry(rec, p)["n"][row[0]]
        fn = float(fa @ n)
        sig.append(-fn / area)
        tau.append(float(np.linalg.norm(fa - fn * n)) / area)
        checks.append(
            _check_within_step(
                name,
                f"τ at failure [Pa] vs c + σ tan φ ({label})",
                c + sig[-1] * tan_phi,
                tau[-1],
                ks * slide_inc[p],
            )
        )
    slope, intercept = np.polyfit(np.asarray(sig), np.asarray(tau), 1)
    return checks + [
        check_close(name, f"fitted slope tan φ ({len(sig)} levels)", tan_phi, slope, 5e-3),
        check_close(name, f"fitted intercept c [Pa] ({len(sig)} levels)", c, intercept, 5e-3),
    ]


# -------------------------------------------------------------------------------------------------- ITZ
def case_itz_reduction(device: str = "cpu") -> list[Check]:
    """An ITZ bond has ξ x the stiffness and λ x the strengths of a mortar bond (docs/spec.md §3).

    Eight pairs, a mortar and an ITZ bond side by side for each test (classes passed to install_bonds):
    tension, compression and twist to failure (each expected after ~1000 steps; with ξ = λ the ITZ
    thresholds in displacement are the mortar ones), and a slow slide for the shear stiffness.
    Stiffnesses are measured at small displacement (k̄_n from the tension and compression pairs' force,
    k̄_s from the twist pairs' moment / J̄ and the sliding pairs' force); their ITZ / mortar ratios must be
    ξ to 1e-6. Strengths are measured as (measured stiffness) x (displacement at the failure step), must be
    the closed forms within one loading step, and their ratios λ within one step.
    """
    name = "itz-reduction"
    tests = ("tension", "compression", "twist", "sliding")
    classes = [cls for _ in tests for cls in (ContactClass.MORTAR, ContactClass.ITZ)]
    rig = _Rig(device, len(classes), classes=[int(c) for c in classes])
    xi, lam = BOND.itz_stiffness_factor, BOND.itz_strength_factor
    inc = {
        "tension": _fail_increment(MORTAR["tensile_opening"]),
        "compression": _fail_increment(MORTAR["compressive_closing"]),
        "twist": _fail_increment(MORTAR["twist_rotation"]),
        "sliding": 0.05 * ITZ["shear_sliding"] / 1100.0,
    }
    motion = {
        "tension": dict(velocity=inc["tension"] / DT * NORMAL),
        "compression": dict(velocity=-inc["compression"] / DT * NORMAL),
        "twist": dict(spin=inc["twist"] / DT * NORMAL),
        "sliding": dict(velocity=inc["sliding"] / DT * TANGENT),
    }
    for t, test in enumerate(tests):
        rig.drive(2 * t, **motion[test])
        rig.drive(2 * t + 1, **motion[test])
    early = rig.run(200, every=100)
    rig.run(900 + AFTER_FAILURE, every=900 + AFTER_FAILURE)

    def stiffness(p: int) -> float:
        """Stiffness of pair p [Pa/m] from its last early sample."""
        test = tests[p // 2]
        f, m = rig.reaction(early, p)
        if test == "twist":
            return float(m[-1] @ NORMAL) / ((early.step[-1] + 1) * inc[test]) / MORTAR["polar"]
        if test == "sliding":
            return (
                float(f[-1] @ TANGENT)
                / float(rig.displacement_after(early, p)[-1] @ TANGENT)
                / MORTAR["area"]
            )
        g = rig.geometry(early, p)
        return float(f[-1] @ g["n"][-1]) / float(g["opening"][-1]) / MORTAR["area"]

    what = {
        "tension": "k_n (tension)",
        "compression": "k_n (compression)",
        "twist": "k_s (twist, M_t / θ J)",
        "sliding": "k_s (sliding)",
    }
    closed = {"tension": "kn", "compression": "kn", "twist": "ks", "sliding": "ks"}
    strength_key = {"tension": "tensile_strength", "compression": "compressive_strength", "twist": "cohesion"}
    mode = {"tension": MODE_TENSION, "compression": MODE_COMPRESSION, "twist": MODE_SHEAR}
    checks = []
    for t, test in enumerate(tests):
        km, ki = stiffness(2 * t), stiffness(2 * t + 1)
        checks += [
            check_close(name, f"mortar {what[test]} [Pa/m] vs closed form", MORTAR[closed[test]], km, 1e-6),
            check_close(name, f"ITZ / mortar {what[test]} vs ξ", xi, ki / km, 1e-6),
        ]
        if test == "sliding":
            continue
        measured = []
        for p, cf, cls in ((2 * t, MORTAR, ContactClass.MORTAR), (2 * t + 1, ITZ, ContactClass.ITZ)):
            label = f"{cls.name} {test}"
            more, e = _event_checks(name, rig, p, mode[test], cf, cls, label)
            checks += more
            if e is None:
                return checks
            k, k_measured = int(e["step"]), stiffness(p)
            if test == "twist":  # τ = k_s R θ, θ after the event step
                strength, step = k_measured * RADIUS * (k + 1) * inc[test], k_measured * RADIUS * inc[test]
            else:  # σ = k_n δ, δ at the start of the event step
                strength, step = k_measured * k * inc[test], k_measured * inc[test]
            checks.append(
                _check_within_step(
                    name,
                    f"measured strength [Pa] vs closed form ({label})",
                    cf[strength_key[test]],
                    strength,
                    step,
                )
            )
            measured.append((strength, step / strength))
        (s_m, step_m), (s_i, step_i) = measured
        ratio, one_step = s_i / s_m, max(step_m, step_i)
        err = abs(ratio - lam) / lam
        checks.append(
            Check(
                name,
                f"ITZ / mortar {strength_key[test].replace('_', ' ')} vs λ (one step)",
                lam,
                ratio,
                err,
                one_step,
                bool(err <= one_step),
            )
        )
    checks.append(
        _check_status(name, rig, 1, STATUS_BROKEN, "an ITZ bond failed in tension: no residual state")
    )
    return checks


# ------------------------------------------------------------------------------------------- residual
def _open_past_failure(rig: _Rig) -> float:
    """Drive pair 0 open so that it fails in tension after ~100 steps; returns the increment Δ [m/step]."""
    inc = _fail_increment(MORTAR["tensile_opening"], 100.37)
    rig.drive(0, velocity=inc / DT * NORMAL)
    return inc


def _residual_force(opening, delta_p):
    """Eq. 8 at a new maximum opening: Ā σ̄_t (δ / δ_p)^(-ð) [N]."""
    return MORTAR["area"] * MORTAR["tensile_strength"] * (opening / delta_p) ** -BOND.residual_exponent


def case_residual_softening(device: str = "cpu") -> list[Check]:
    """After tensile failure a mortar bond's normal force follows Ā σ̄_t (δ / δ_p)^(-0.7) (Eq. 8), to 20 δ_p.

    Δ = δ* / 100.37 per step (failure after ~100 steps); from 1.2 δ_p on the opening rate is ten-fold.
    δ_p is the state's ``bond_opening_at_failure``; the force is F_A . n at the start-of-step opening δ,
    every step a new maximum. The docs/spec.md §10 numbers at 2 δ_p and 10 δ_p are read off the samples
    (log-log interpolation, exact for a power law).
    """
    name = "residual-softening"
    rig = _Rig(device, 1)
    inc = _open_past_failure(rig)
    first = rig.run(120)
    rig.drive(0, velocity=10.0 * inc / DT * NORMAL)
    second = rig.run(190, every=5)
    delta_p = float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]])
    checks, e = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR)
    if e is None:
        return checks
    k = int(e["step"])
    opening, force, at_max = [], [], []
    for rec in (first, second):
        g = rig.geometry(rec, 0)
        f, _ = rig.reaction(rec, 0)
        keep = rec.step > k
        opening.append(g["opening"][keep])
        force.append(np.einsum("ij,ij->i", f, g["n"])[keep])
        at_max.append(rec.bond["force_at_max"][keep, rig.bond[0]])
    opening, force, at_max = (np.concatenate(x) for x in (opening, force, at_max))
    ratio = opening / delta_p
    checks += [
        check_close(name, "δ_p [m] vs the opening at the failure step", k * inc, delta_p, KINEMATIC),
        _check_status(name, rig, 0, STATUS_RESIDUAL, "a mortar bond failed in tension"),
        check_true(
            name,
            "samples span 1 δ_p to >= 19.5 δ_p (largest / δ_p)",
            ratio.min() < 1.1 and ratio.max() >= 19.5,
            ratio.max(),
        ),
        check_below(
            name,
            f"|F_n / (A σ_t (δ/δ_p)^-0.7) - 1| (worst of {len(ratio)} steps)",
            1e-6,
            _max_rel(force, _residual_force(opening, delta_p)),
        ),
        check_below(name, "|recorded F_im / F_n - 1| (worst step)", 1e-9, _max_rel(at_max, force)),
    ]
    for x, key in ((2.0, "residual_force_2"), (10.0, "residual_force_10")):
        got = math.exp(float(np.interp(math.log(x), np.log(ratio), np.log(force))))
        checks.append(
            check_close(name, f"residual force at {x:g} δ_p [N] vs docs/spec.md §10", MORTAR[key], got, 1e-6)
        )
    return checks


def case_residual_unload_reload(device: str = "cpu") -> list[Check]:
    """Residual bond: open to ~5 δ_p, partly close (force 0), reopen (0 until δ_max, then the power law
    with the same δ_p), close into compression (the linear contact k_n^i U_n, k_n^i = 4ER in series,
    and nothing in parallel). Every step is checked against the branch its opening selects."""
    name = "residual-unload-reload"
    rig = _Rig(device, 1)
    inc = _open_past_failure(rig)
    v = inc / DT * NORMAL
    records = []
    for velocity, steps in ((v, 500), (-v, 300), (v, 600), (-3.0 * v, 330)):
        rig.drive(0, velocity=velocity)
        records.append(rig.run(steps))
    checks, e = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR, "one, none after")
    if e is None:
        return checks
    k = int(e["step"])
    delta_p = k * inc
    area_st = MORTAR["area"] * MORTAR["tensile_strength"]
    kc = MORTAR["contact_kn"]
    delta_max = 0.0
    errors = {"zero": 0.0, "law": 0.0, "contact": 0.0}
    counts = {"zero": 0, "law": 0, "contact": 0}
    for rec in records:
        g = rig.geometry(rec, 0)
        f, _ = rig.reaction(rec, 0)
        fn = np.einsum("ij,ij->i", f, g["n"])
        for s, d, u, force in zip(rec.step, g["opening"], g["overlap"], fn, strict=True):
            if s <= k:
                continue
            if d >= delta_max * (1.0 + 1e-9):  # a new maximum: the power law
                delta_max = d
                branch, err = "law", abs(force / _residual_force(d, delta_p) - 1.0)
            elif 0.0 <= d < delta_max * (1.0 - 1e-9):  # partly closed: no force
                branch, err = "zero", abs(force) / area_st
            elif d < 0.0 and u > 0.0:  # closed into compression: F_n = -k_n^i U_n (tension positive)
                branch, err = "contact", abs(force + kc * u) / (kc * u)
            else:
                continue  # within rounding of δ_max: either branch is right
            counts[branch] += 1
            errors[branch] = max(errors[branch], err)
    state = rig.state
    return checks + [
        check_close(
            name,
            "δ_p [m] (state) vs the opening at the failure step",
            delta_p,
            float(state.bond_opening_at_failure.numpy()[rig.bond[0]]),
            KINEMATIC,
        ),
        check_below(
            name, f"|F_n| / (A σ_t) while 0 <= δ < δ_max ({counts['zero']} steps)", 1e-12, errors["zero"]
        ),
        check_below(
            name,
            f"|F_n / (A σ_t (δ/δ_p)^-0.7) - 1| at new maxima ({counts['law']} steps)",
            1e-6,
            errors["law"],
        ),
        check_below(
            name,
            f"|F_n + k_n^i U_n| / (k_n^i U_n) in compression ({counts['contact']} steps)",
            1e-6,
            errors["contact"],
        ),
        check_true(
            name,
            "every branch visited >= 50 steps (fewest)",
            min(counts.values()) >= 50,
            min(counts.values()),
        ),
        check_close(
            name,
            "δ_max [m] (state) vs the largest opening",
            delta_max,
            float(state.bond_opening_max.numpy()[rig.bond[0]]),
            1e-12,
        ),
        _check_status(name, rig, 0, STATUS_RESIDUAL, "still residual after closing"),
    ]


def case_residual_shear_cap(device: str = "cpu") -> list[Check]:
    """Residual bond: shear force capped at (τ̄ / σ̄_t) |F̄_n^im| with τ̄ = c (Eq. 9-10, [choice]).

    Open to ~3 δ_p, hold the opening, slide B along t0 to twice the sliding at which k̄_s Ā s reaches the
    cap. Below the cap the shear is the elastic k̄_s Ā s; above it |F_s| = (c / σ̄_t) |F_im|, with F_im the
    state's force at maximum opening after the same step (the sliding opens the pair slightly, s² / 2L, so
    F_im creeps down), itself Ā σ̄_t (δ_max / δ_p)^(-0.7).
    """
    name = "residual-shear-cap"
    rig = _Rig(device, 1)
    _open_past_failure(rig)
    rig.run(300, every=50)
    delta = float(rig.state.bond_opening_max.numpy()[rig.bond[0]])
    delta_p = float(rig.state.bond_opening_at_failure.numpy()[rig.bond[0]])
    ratio = MORTAR["cohesion"] / MORTAR["tensile_strength"]
    slide = ratio * _residual_force(delta, delta_p) / MORTAR["ks_area"] / 200.37  # cap after ~200 steps
    rig.drive(0, velocity=slide / DT * TANGENT)
    start = rig.state.body_q.numpy()[rig.ib[0]].copy()
    rec = rig.run(400)
    g = rig.geometry(rec, 0)
    f, _ = rig.reaction(rec, 0)
    fn = np.einsum("ij,ij->i", f, g["n"])
    fs = np.linalg.norm(f - fn[:, None] * g["n"], axis=1)
    s = (rec.x[:, rig.ib[0]] + rec.v[:, rig.ib[0]] * DT - start) @ TANGENT  # sliding after each step
    f_im = rec.bond["force_at_max"][:, rig.bond[0]]
    cap = ratio * np.abs(f_im)
    elastic = MORTAR["ks_area"] * s
    below, above = elastic < 0.99 * cap, elastic > 1.01 * cap
    residual = bool(np.all(rec.bond["status"][:, rig.bond[0]] == STATUS_RESIDUAL))
    checks, _ = _event_checks(name, rig, 0, MODE_TENSION, MORTAR, ContactClass.MORTAR, "the tensile failure")
    return checks + [
        check_true(name, "bond residual throughout the sliding", residual),
        check_true(
            name,
            "steps below and above the cap, >= 100 each (fewest)",
            min(below.sum(), above.sum()) >= 100,
            min(below.sum(), above.sum()),
        ),
        check_below(
            name,
            f"below the cap: |F_s / (k_s A s) - 1| (worst of {below.sum()} steps)",
            1e-6,
            _max_rel(fs[below], elastic[below]),
        ),
        check_below(
            name,
            f"above the cap: |F_s / ((c/σ_t) |F_im|) - 1| (worst of {above.sum()} steps)",
            1e-6,
            _max_rel(fs[above], cap[above]),
        ),
        check_below(
            name,
            "|F_im / (A σ_t (δ_max/δ_p)^-0.7) - 1| (worst step)",
            1e-9,
            _max_rel(f_im, _residual_force(rec.bond["opening_max"][:, rig.bond[0]], delta_p)),
        ),
        check_below(
            name,
            "|F_n / (A σ_t (δ/δ_p)^-0.7) - 1| while sliding opens the pair (worst step)",
            1e-6,
            _max_rel(fn, _residual_force(g["opening"], delta_p)),
        ),
    ]


#: The bond verification cases by their fixed names (merged into warpdem.verification.CASES).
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
