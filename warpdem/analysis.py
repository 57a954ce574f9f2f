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


def analyse(series: dict, test: str, experiment: CompressionExperiment | None = None) -> dict:
    """The summary numbers of a test from its measurement series (keys ``strain``, ``stress`` [Pa],
    ``cracks_total``): peak, crack propagation point and ratio, residual stress at twice the peak
    strain, and the experiment comparison (compression, where one exists)."""
    strain, stress = np.asarray(series["strain"]), np.asarray(series["stress"])
    if strain.size == 0:
        keys = ("peak_stress_mpa", "peak_strain", "crack_propagation_stress_mpa", "crack_propagation_strain",
                "crack_propagation_ratio", "residual_stress_2x_peak_mpa")  # fmt: skip
        return {**dict.fromkeys(keys, math.nan), "experiment": None}
    f_p, e_p, _ = peak(strain, stress)
    point = crack_propagation_point(strain, series["cracks_total"], stress=stress)
    out = {
        "peak_stress_mpa": f_p / 1e6,
        "peak_strain": e_p,
        "crack_propagation_stress_mpa": point.stress / 1e6 if point else math.nan,
        "crack_propagation_strain": point.strain if point else math.nan,
        "crack_propagation_ratio": point.stress / f_p if point and f_p > 0 else math.nan,
        "residual_stress_2x_peak_mpa": residual_stress(strain, stress, 2.0 * e_p) / 1e6,
        "experiment": None,
    }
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
