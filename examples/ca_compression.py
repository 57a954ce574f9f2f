"""Group CA uniaxial compression test from a specimen file, compared with the experiment (Eq. 37).

    python examples/ca_compression.py [cpu|cuda]

Builds (once) and saves the specimen to out/examples/ca.h5 as `warpdem specimen` does, runs the test
into out/examples/ca_compression/ (a second call resumes it if it was stopped), and prints the peak
against the experiment: f_p = 24.54 MPa, ε_p = 1.54e-3. CPU: the reduced scene (scale 0.4, speed x 20).
"""

import sys
from pathlib import Path

import warp as wp

from warpdem.loading import LoadingOptions, LoadingRun, read_results
from warpdem.loading.report import write_report
from warpdem.record import load_checkpoint, save_checkpoint
from warpdem.specimen.build import build_specimen

OUT = Path("out/examples")


def main(device: str | None = None) -> None:
    wp.init()
    device = device or ("cuda" if wp.is_cuda_available() else "cpu")
    scale = 1.0 if device.startswith("cuda") else 0.4
    specimen_file = OUT / "ca.h5"
    if not specimen_file.exists():
        result = build_specimen("CA", scale=scale, device=device)
        OUT.mkdir(parents=True, exist_ok=True)
        attrs = {"preset": "CA", "scale": scale}
        save_checkpoint(specimen_file, result.model, result.state, extra_attrs=attrs)
    out = OUT / "ca_compression"
    if (out / "results.h5").exists():
        run = LoadingRun.resume(out, device=device)  # goes on from a stop; ends at once if it finished
    else:
        model, state, _ = load_checkpoint(specimen_file, device)
        options = LoadingOptions(test="compression", rate_factor=1.0 if scale == 1.0 else 20.0)
        run = LoadingRun(model, state, options, out, meta={"preset": "CA", "group": "CA", "scale": scale})
    run.run()
    summary = write_report(out)
    results = read_results(out)
    print(f"{len(results['series']['step'])} measurements, {len(results['cracks']['step'])} cracks")
    e = summary["experiment"]
    print(f"peak {summary['peak_stress_mpa']:.2f} MPa at {summary['peak_strain']:.2e}; experiment "
          f"{e['peak_stress_mpa']:.2f} MPa ({100 * e['peak_stress_rel_error']:+.1f} %)")  # fmt: skip
    print(f"figures and loading.usdc in {out}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
