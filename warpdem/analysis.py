"""What a concrete researcher reads from a loading test (docs/spec.md §9): peak stress and strain, the crack
propagation point, residual stress, and the comparison with the experiment. Pure numpy, so it runs on
saved results (``warpdem report``) as well as at the end of a run; ``docs/analysis.md`` defines each
quantity.

Conventions: strain and stress are positive in the sense of the test (elongation and tensile stress in
tension, shortening and compressive stress in compression); stress in Pa; cumulative crack counts.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from warpdem.kernels.enums import Phase

from .bond_params import CompressionExperiment, empirical_compression_curve


@dataclasses.dataclass(frozen=True)
class CrackPropagationPoint:
    """The knee of the cumulative crack count (see :func:`crack_propagation_point`).

    strain: at the knee; stress [Pa] there (interpolated on the stress-strain curve); index: the
    sample nearest the knee; slope_before / slope_after: of the two fitted lines [cracks per unit
    strain]; fit_rms: RMS residual of the fit [cracks].
    """

    strain: float
    stress: float
    index: int
    slope_before: float
    slope_after: float
    fit_rms: float


def peak(strain, stress) -> tuple[float, float, int]:
    """(peak stress [Pa], strain at it, sample index) of a stress-strain series."""
    stress = np.asarray(stress, dtype=float)
    if stress.size == 0:
        raise ValueError("peak: empty stress series")
    k = int(np.argmax(stress))
    return float(stress[k]), float(np.asarray(strain, dtype=float)[k]), k


def _hinge_fit(x: np.ndarray, y: np.ndarray, knee: float) -> tuple[float, float, float]:
    """Least-squares y ~ a + s1 x + s2 max(0, x - knee): returns (s1, s1 + s2, sum of squared residuals)."""
    design = np.stack([np.ones_like(x), x, np.maximum(0.0, x - knee)], axis=1)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    residual = y - design @ coef
    return float(coef[1]), float(coef[1] + coef[2]), float(residual @ residual)


def crack_propagation_point(strain, cracks, stress=None, end_strain=None, min_cracks=5):
    """The crack propagation point: where the cumulative crack count turns from slow to rapid growth.

    Algorithm (``docs/analysis.md``): take the samples up to ``end_strain`` (default: the peak strain
    of ``stress`` if given, else all) and fit a continuous two-segment line (a hinge) to crack count vs
    strain by least squares, for every sample strain between the 5th and the 95th percentile of the
    window as the hinge; the hinge with the smallest squared error whose second slope is steeper than
    the first is the point. Least squares over the whole window makes it insensitive to sample noise
    and to the first few scattered cracks, which a threshold ("first crack", "N cracks") is not.

    Returns:
        :class:`CrackPropagationPoint`, or ``None`` when the window holds fewer than ``min_cracks``
        cracks or fewer than 8 samples, or no hinge steepens.
    """
    strain = np.asarray(strain, dtype=float)
    cracks = np.asarray(cracks, dtype=float)
    if strain.shape != cracks.shape:
        raise ValueError(f"crack_propagation_point: strain {strain.shape} and cracks {cracks.shape} differ")
    if end_strain is None and stress is not None:
        end_strain = peak(strain, stress)[1]
    window = np.ones(strain.shape, dtype=bool) if end_strain is None else strain <= end_strain
    x, y = strain[window], cracks[window]
    if x.size < 8 or (y.max(initial=0.0) - y.min(initial=0.0)) < min_cracks:
        return None
    lo, hi = np.percentile(x, [5.0, 95.0])
    best = None
    for knee in np.unique(x[(x >= lo) & (x <= hi)]):
        before, after, sse = _hinge_fit(x, y, knee)
        if after > before and (best is None or sse < best[3]):
            best = (knee, before, after, sse)
    if best is None:
        return None
    knee, before, after, sse = best
    index = int(np.argmin(np.abs(strain - knee)))
    # The stress of the sample at the knee (strain may be noisy, so no interpolation along it).
    knee_stress = math.nan if stress is None else float(np.asarray(stress, dtype=float)[index])
    return CrackPropagationPoint(float(knee), knee_stress, index, before, after, math.sqrt(sse / x.size))


def residual_stress(strain, stress, at_strain: float) -> float:
    """Stress [Pa] at ``at_strain`` on the post-peak branch (linear interpolation); ``nan`` if the series
    does not reach that strain."""
    strain = np.asarray(strain, dtype=float)
    stress = np.asarray(stress, dtype=float)
    _, _, k = peak(strain, stress)
    post_x, post_y = strain[k:], stress[k:]
    if post_x.size == 0 or post_x.max() < at_strain:
        return math.nan
    j = int(np.argmax(post_x >= at_strain))
    if j == 0:
        return float(post_y[0])
    x0, x1, y0, y1 = post_x[j - 1], post_x[j], post_y[j - 1], post_y[j]
    return float(y0 + (y1 - y0) * (at_strain - x0) / (x1 - x0)) if x1 > x0 else float(y1)


def compare_with_experiment(strain, stress, experiment: CompressionExperiment) -> dict:
    """Peak stress and strain against the experiment, and the RMS distance of the simulated curve from
    the empirical curve (Eq. 37) over 0 <= ε <= 2 ε_p, relative to f_p."""
    f_sim, e_sim, _ = peak(strain, stress)
    strain = np.asarray(strain, dtype=float)
    stress = np.asarray(stress, dtype=float)
    window = (strain >= 0.0) & (strain <= 2.0 * experiment.peak_strain)
    curve = empirical_compression_curve(
        strain[window], experiment.peak_stress, experiment.peak_strain, experiment.chi, experiment.beta
    )
    rms = math.nan
    if window.any():
        rms = float(np.sqrt(np.mean((stress[window] - curve) ** 2)) / experiment.peak_stress)
    return {
        "group": experiment.name,
        "peak_stress_mpa": experiment.peak_stress / 1e6,
        "peak_strain": experiment.peak_strain,
        "chi": experiment.chi,
        "beta": experiment.beta,
        "peak_stress_rel_error": (f_sim - experiment.peak_stress) / experiment.peak_stress,
        "peak_strain_rel_error": (e_sim - experiment.peak_strain) / experiment.peak_strain,
        "curve_rms_rel_error": rms,
    }


def reached_peak(strain, stress, floor: float = 0.0, drop: float = 0.9) -> bool:
    """Whether the series has passed its peak: the largest stress exceeds ``floor`` [Pa] and a later sample
    has fallen below ``drop`` x it (the loading run's stop rule without its strain condition). A curve
    still rising when the run stopped (``--max-steps``, Ctrl-C, kill) has no peak yet: its largest stress
    is only a lower bound of the peak."""
    stress = np.asarray(stress, dtype=float)
    if stress.size < 2:
        return False
    f_max, _, k = peak(strain, stress)
    return bool(f_max > floor and np.any(stress[k + 1 :] < drop * f_max))


#: Quasi-static guard (:func:`quasi_static_check`): the largest kinetic energy / external work at the peak.
#: Measured 7.6e-4 (tension) and 4.9e-4 (compression) on the Φ30 mm test specimen at 40 x the paper's
#: rates, 0.3-0.5 at 1000 x (CPU, 2026-12-17): a limit 65x above the trusted runs.
QUASI_STATIC_KE_RATIO = 0.05
#: ... the largest force-weighted platen imbalance Σ|F_top + F_bottom| / Σ mean|F| up to the peak
#: (inertia makes the two platens carry different forces). Measured 0.013 (tension) and 0.021
#: (compression) at 40 x.
QUASI_STATIC_IMBALANCE = 0.2
#: ... the fewest samples up to the peak: fewer cannot place the peak or the crack propagation point.
MIN_SAMPLES_TO_PEAK = 20


def quasi_static_check(series: dict, volume_m3: float, max_strain_step: float | None = None,
                       floor: float = 0.0, drop: float = 0.9) -> dict:  # fmt: skip
    """Whether a run's result can be trusted as quasi-static, from its series (columns ``strain``,
    ``strain_platen``, ``stress``, ``stress_top``, ``stress_bottom`` [Pa], ``kinetic_energy`` [J]).

    Evaluated over the samples up to the peak; when the curve has no peak yet (:func:`reached_peak`),
    only the strain between samples is checked (no peak is claimed, and early in a test the start-up
    velocity field and the seating of the platens dominate the other two ratios):

    * ``samples_to_peak`` >= :data:`MIN_SAMPLES_TO_PEAK` (only when a peak was reached);
    * the largest platen strain between two samples <= 1.25 x ``max_strain_step`` (the loading run keeps
      it below ``max_strain_step``; 25 % for timestep changes between its checks);
    * kinetic energy / external work W at the peak <= :data:`QUASI_STATIC_KE_RATIO`, with
      W = ``volume_m3`` ∫ σ dε_platen (trapezoids; volume = area x H0 [m^3]); evaluated only once the
      stress there exceeds ``floor`` (early in a run the start-up velocity field dominates);
    * force-weighted platen imbalance <= :data:`QUASI_STATIC_IMBALANCE`, over the samples whose stress
      exceeds ``floor``.

    Returns ``{"ok", "failures" (one phrase each), "samples_to_peak", "max_strain_step",
    "ke_work_ratio", "platen_imbalance", "limits"}``; NaN where not evaluated.
    """
    strain = np.asarray(series["strain"], dtype=float)
    stress = np.asarray(series["stress"], dtype=float)
    limits = {"ke_work_ratio": QUASI_STATIC_KE_RATIO, "platen_imbalance": QUASI_STATIC_IMBALANCE,
              "samples_to_peak": MIN_SAMPLES_TO_PEAK, "max_strain_step": max_strain_step}  # fmt: skip
    out = {"ok": True, "failures": [], "samples_to_peak": 0, "max_strain_step": math.nan,
           "ke_work_ratio": math.nan, "platen_imbalance": math.nan, "limits": limits}  # fmt: skip
    if stress.size < 2:
        return out
    has_peak = reached_peak(strain, stress, floor, drop)
    k = peak(strain, stress)[2] if has_peak else stress.size - 1
    window = slice(0, k + 1)
    out["samples_to_peak"] = k + 1
    if has_peak and k + 1 < MIN_SAMPLES_TO_PEAK:
        out["failures"].append(f"{k + 1} samples up to the peak (at least {MIN_SAMPLES_TO_PEAK})")
    platen = np.asarray(series["strain_platen"], dtype=float)
    steps = np.abs(np.diff(platen[window]))
    if steps.size:
        out["max_strain_step"] = float(steps.max())
        if max_strain_step is not None and steps.max() > 1.25 * max_strain_step:
            out["failures"].append(
                f"strain between samples {steps.max():.2e} (at most {max_strain_step:.2e})"
            )
    if not has_peak:
        # No peak is claimed, so there is no result to judge beyond the sampling: early in a test the
        # start-up velocity field and the seating of the platens dominate both ratios below (measured on
        # the Φ30 mm specimen at x20 compression, 0.5 MPa into the test: imbalance 0.49, KE/W 0.028).
        out["ok"] = not out["failures"]
        return out
    work = volume_m3 * np.sum(0.5 * (stress[1 : k + 1] + stress[:k]) * np.diff(platen[window]))
    if stress[k] > floor and work > 0.0:
        ratio = float(np.asarray(series["kinetic_energy"], dtype=float)[k] / work)
        out["ke_work_ratio"] = ratio
        if ratio > QUASI_STATIC_KE_RATIO:
            out["failures"].append(f"kinetic energy {ratio:.2f} of the work at the peak (at most "
                                   f"{QUASI_STATIC_KE_RATIO:g})")  # fmt: skip
    # Over the samples above the floor only: while the platens seat, both forces are near zero and
    # their difference is noise of the contacts coming and going.
    loaded = stress[window] > floor
    top = np.asarray(series["stress_top"], dtype=float)[window][loaded]
    bottom = np.asarray(series["stress_bottom"], dtype=float)[window][loaded]
    mean_force = np.sum(0.5 * (np.abs(top) + np.abs(bottom)))
    if mean_force > 0.0:
        imbalance = float(np.sum(np.abs(top - bottom)) / mean_force)
        out["platen_imbalance"] = imbalance
        if imbalance > QUASI_STATIC_IMBALANCE:
            out["failures"].append(f"platen imbalance {imbalance:.2f} (at most {QUASI_STATIC_IMBALANCE:g})")
    out["ok"] = not out["failures"]
    return out


def crack_band(crack_z, z_low: float, z_high: float, slabs: int = 10) -> dict:
    """Where along the axis the cracks gather: the specimen's height [z_low, z_high] [m] cut into
    ``slabs`` equal slabs, the one holding the most crack events. Returns ``height_fraction`` (its centre,
    0 at the bottom end, 1 at the top) and ``share`` (its fraction of all events; 1 / slabs if they are
    spread evenly), NaN without cracks. A tension specimen that fails on one plane shows a large share."""
    z = np.asarray(crack_z, dtype=float)
    if z.size == 0 or not z_high > z_low:
        return {"height_fraction": math.nan, "share": math.nan}
    counts, _ = np.histogram(np.clip((z - z_low) / (z_high - z_low), 0.0, 1.0), bins=slabs, range=(0.0, 1.0))
    k = int(np.argmax(counts))
    return {"height_fraction": (k + 0.5) / slabs, "share": float(counts[k] / z.size)}


def analyse(series: dict, test: str, experiment: CompressionExperiment | None = None,
            peak_floor: float = 0.0, peak_drop: float = 0.9) -> dict:  # fmt: skip
    """The summary numbers of a test from its measurement series (keys ``strain``, ``stress`` [Pa],
    ``cracks_total``): whether the peak was reached (:func:`reached_peak` with ``peak_floor`` [Pa] and
    ``peak_drop``), the peak, crack propagation point and ratio, residual stress at twice the peak
    strain, and the experiment comparison (compression, where one exists). Without a peak these are
    NaN and the comparison ``None``: the largest stress so far (``max_stress_mpa``) is only a lower
    bound of the peak, and comparing it with the experiment would report a meaningless error."""
    strain, stress = np.asarray(series["strain"]), np.asarray(series["stress"])
    keys = ("peak_stress_mpa", "peak_strain", "crack_propagation_stress_mpa", "crack_propagation_strain",
            "crack_propagation_ratio", "residual_stress_2x_peak_mpa", "max_stress_mpa",
            "max_stress_strain")  # fmt: skip
    out = {**dict.fromkeys(keys, math.nan), "reached_peak": False, "experiment": None}
    if strain.size == 0:
        return out
    f_p, e_p, _ = peak(strain, stress)
    out.update(max_stress_mpa=f_p / 1e6, max_stress_strain=e_p)
    if not reached_peak(strain, stress, peak_floor, peak_drop):
        return out
    point = crack_propagation_point(strain, series["cracks_total"], stress=stress)
    out.update({
        "reached_peak": True,
        "peak_stress_mpa": f_p / 1e6,
        "peak_strain": e_p,
        "crack_propagation_stress_mpa": point.stress / 1e6 if point else math.nan,
        "crack_propagation_strain": point.strain if point else math.nan,
        "crack_propagation_ratio": point.stress / f_p if point and f_p > 0 else math.nan,
        "residual_stress_2x_peak_mpa": residual_stress(strain, stress, 2.0 * e_p) / 1e6,
    })  # fmt: skip
    if experiment is not None and test == "compression":
        out["experiment"] = compare_with_experiment(strain, stress, experiment)
    return out


def displacement_component(results: dict, displacement: np.ndarray) -> tuple[np.ndarray, str]:
    """Axial (tension) or radial (compression) displacement [m] per particle, and its label.

    The radial displacement is taken after removing the specimen's mean lateral displacement: a
    sideways drift of the whole specimen would otherwise show as expansion on one side and contraction
    on the other."""
    if results["options"]["test"] == "tension":
        return displacement[:, 2], "axial displacement u_z (µm)"
    x0 = results["x_start"]
    spec = results["particle_phase"] != Phase.PLATEN
    centre = 0.5 * (x0[spec].min(axis=0) + x0[spec].max(axis=0))
    radial = x0[:, :2] - centre[:2]
    norm = np.maximum(np.linalg.norm(radial, axis=1), 1e-12)
    lateral = displacement[:, :2] - displacement[spec, :2].mean(axis=0)
    return np.sum(lateral * radial, axis=1) / norm, "radial displacement u_r (µm)"
