"""Bit-identity check of specimen builds, for refactors of warpdem/specimen: build a few small specimens on
the CPU, save each as the .h5 of ``warpdem specimen`` plus its summary .json; a later run compares every
HDF5 dataset and attribute with np.array_equal and every summary key with ==, so a change that alters one
bit of a specimen (or one summary value) shows. Only the wall-clock keys (``generation_seconds``,
``stage_seconds``) and the file's creation time are left out.

Each case is built in a fresh interpreter, so that no case depends on what the process built before it.

    python bench/specimen_identity.py save  [--out /tmp/warpdem_specimens]   # before the change
    python bench/specimen_identity.py check [--out /tmp/warpdem_specimens]   # after it: exit 1 if any differ
    python bench/specimen_identity.py check --only small,cli_ca_s0           # a subset

Cases (each takes its own code path of the builder):

* ``small``: the Φ30 x 30 mm specimen of tests/test_specimen_build.py (clumps, fine aggregate, mortar),
  seed 3, through ``build_specimen``;
* ``small_nolid``: the same with ``press_speed=0`` (no lid, no press rounds), ``platen_bonds=True`` and
  an explicit bond gap, seed 4. Not ``deterministic=True``: on the CPU such a build does not repeat
  (measured 2026-12-17, this case with the flag, before and after the refactor: six builds gave 941 to
  947 mortar spheres and 20,500 to 24,000 compaction steps; without it, two builds in one process gave
  949 and 949), so it cannot serve as a reference;
* ``cli_ca_s0``, ``cli_ca_s1``: ``warpdem specimen --preset CA --scale 0.25`` with seeds 0 and 1;
* ``cli_ca_margin``: the same, seed 0, ``--press-margin 0.15 --mortar-surplus 1.0``;
* ``mortar_shear``: ``build_mortar_specimen("shear", "MA", scale=0.5)`` (no aggregate, shear plates as a
  platens function, capping).

About 10 minutes on one idle CPU core with a warm kernel cache.
"""

import argparse
import json
import os
import subprocess
import sys
import time

import h5py
import numpy as np

#: Summary keys that measure wall-clock time: different on every run.
TIMING_KEYS = ("generation_seconds", "stage_seconds")
#: HDF5 attributes that differ on every run: the creation time.
VOLATILE = ("checkpoint/@created",)
MM = 1e-3

parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
parser.add_argument("mode", choices=("save", "check", "case"))
parser.add_argument("case", nargs="?", help="(mode case: the case to build, then its output path)")
parser.add_argument("path", nargs="?")
parser.add_argument("--out", default="/tmp/warpdem_specimens", help="folder of the reference and run files")
parser.add_argument("--only", default=None, help="comma-separated case names (default: all)")
args = parser.parse_args()


def _small():
    from warpdem.specimen.gradation import Cylinder, Mix, MixComponent

    mix = Mix(
        (
            MixComponent("aggregate 4", 8 * MM, 10 * MM, 8.0, "clump", "D"),
            MixComponent("fine aggregate", 4.75 * MM, 8 * MM, 8.0, "sphere", "sphere"),
        ),
        mortar_percent=84.0,
    )
    return (Cylinder(0.03, 0.03), mix)


def _api(path, templates, **kwargs):
    """Build with build_specimen(**kwargs) and write path (.h5) and its .json as the CLI does."""
    from warpdem.specimen.build import build_specimen

    result = build_specimen(_small(), template_cache=templates, progress=False, device="cpu", **kwargs)
    _write(path, result)


def _mortar(path, templates):
    from warpdem.specimen.mortar import build_mortar_specimen

    result = build_mortar_specimen("shear", "MA", scale=0.5, seed=2, device="cpu", template_cache=templates)
    _write(path, result)


def _write(path, result):
    from warpdem.record import save_checkpoint

    save_checkpoint(path, result.model, result.state, extra_attrs={"case": "specimen_identity"})
    with open(path[:-3] + ".json", "w") as f:
        json.dump(result.summary, f, indent=2, default=float)


def _cli(path, *options):
    cmd = [sys.executable, "-m", "warpdem", "specimen", "--preset", "CA", "--scale", "0.25",
           "--device", "cpu", "--out", path, *options]  # fmt: skip
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


CASES = {
    "small": lambda p, t: _api(p, t, seed=3),
    "small_nolid": lambda p, t: _api(p, t, seed=4, press_speed=0.0, platen_bonds=True,
                                     bond_gap_tolerance=0.1e-3),  # fmt: skip
    "cli_ca_s0": lambda p, t: _cli(p, "--seed", "0"),
    "cli_ca_s1": lambda p, t: _cli(p, "--seed", "1"),
    "cli_ca_margin": lambda p, t: _cli(p, "--seed", "0", "--press-margin", "0.15", "--mortar-surplus", "1.0"),
    "mortar_shear": _mortar,
}


def _datasets(path):
    """{name: array} of every dataset and {name/@attr: value} of every attribute of an HDF5 file."""
    out = {}

    def visit(name, obj):
        for k, v in obj.attrs.items():
            out[f"{name}/@{k}"] = np.asarray(v)
        if isinstance(obj, h5py.Dataset):
            out[name] = obj[()]

    with h5py.File(path, "r") as f:
        for k, v in f.attrs.items():
            out[f"/@{k}"] = np.asarray(v)
        f.visititems(visit)
    return out


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


def _compare(ref_h5, new_h5):
    bad = []
    ref, new = _datasets(ref_h5), _datasets(new_h5)
    bad += [f"h5 {k}" for k in sorted(set(ref) ^ set(new))]
    bad += [f"h5 {k}" for k in sorted(set(ref) & set(new)) if k not in VOLATILE and not _same(ref[k], new[k])]
    with open(ref_h5[:-3] + ".json") as f:
        rs = json.load(f)
    with open(new_h5[:-3] + ".json") as f:
        ns = json.load(f)
    bad += [f"summary key {k}" for k in sorted(set(rs) ^ set(ns))]
    bad += [f"summary {k}" for k in sorted(set(rs) & set(ns)) if k not in TIMING_KEYS and rs[k] != ns[k]]
    if set(rs.get("stage_seconds", {})) != set(ns.get("stage_seconds", {})):
        bad.append("summary stage_seconds keys")
    return bad, len(ref)


os.makedirs(args.out, exist_ok=True)
templates = os.path.join(args.out, "templates")
if args.mode == "case":
    CASES[args.case](args.path, templates)
    sys.exit(0)
names = list(CASES) if args.only is None else args.only.split(",")
failed = []
for name in names:
    t0 = time.time()
    ref = os.path.join(args.out, f"ref_{name}.h5")
    path = ref if args.mode == "save" else os.path.join(args.out, f"new_{name}.h5")
    subprocess.run([sys.executable, __file__, "case", name, path, "--out", args.out], check=True,
                   stderr=subprocess.DEVNULL)  # fmt: skip
    if args.mode == "save":
        print(f"{name}: saved {path} ({time.time() - t0:.0f} s)", flush=True)
        continue
    bad, n = _compare(ref, path)
    print(f"{name}: compared {n} datasets/attributes and the summary ({time.time() - t0:.0f} s); "
          f"differ: {bad}", flush=True)  # fmt: skip
    failed += [f"{name}: {b}" for b in bad]
if args.mode == "check":
    print("all bit-identical" if not failed else f"{len(failed)} differences")
    sys.exit(1 if failed else 0)
