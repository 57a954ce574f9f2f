"""Group CA uniaxial tension test through the Python API: build the specimen, glue the platens on,
pull, and write results, figures and the USD stage to out/examples/ca_tension/.

    python examples/ca_tension.py [cpu|cuda]

With CUDA: the full Φ72 × 155.6 mm specimen at the paper's platen speed (0.25 mm/s each). On a CPU: the
reduced test of the README (specimen scale 0.4, speed x 20), a few minutes.
"""

import sys

import warp as wp

from warpdem.loading import LoadingOptions, LoadingRun
from warpdem.loading.report import text_summary, write_report
from warpdem.specimen.build import build_specimen


def main(device: str | None = None) -> dict:
    wp.init()
    device = device or ("cuda" if wp.is_cuda_available() else "cpu")
    full = device.startswith("cuda")
    specimen = build_specimen("CA", scale=1.0 if full else 0.4, seed=0, device=device)
    options = LoadingOptions(test="tension", rate_factor=1.0 if full else 20.0)
    run = LoadingRun(specimen.model, specimen.state, options, "out/examples/ca_tension",
                     meta={"preset": "CA", "group": "CA", "scale": 1.0 if full else 0.4})  # fmt: skip
    run.run()
    summary = write_report(run.out_dir)
    print(text_summary(summary))
    return summary


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
