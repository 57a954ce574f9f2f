"""CPU side by side with YADE: the same bonded cylinder in warpdem and in YADE, timed in one run.

    python bench/yade_compare.py                    # ~40k spheres, 1000 timed steps, YADE 1 and 2 threads
    python bench/yade_compare.py --cpm              # also YADE's CPM concrete model (no moments)
    python bench/yade_compare.py --smoke            # ~3k spheres, 100 steps (CI-size check)
    python bench/yade_compare.py --particles 20000 --out docs/results/yade_compare_cpu.jsonl
    python bench/yade_compare.py --repeat 2         # two rounds of all cases, the fastest of each counts
    python bench/yade_compare.py --verlet-dist 0.5 0.1  # YADE's default collider reach and warpdem's

The scene, identical in both codes: mortar spheres (r = 1.33 mm, E = 20.4 GPa, nu = 0.2,
2200 kg/m^3, friction 1.02) on a body-centred cubic lattice of touching spheres (cube edge 4r/sqrt 3:
each sphere touches its 8 body-diagonal neighbours, the next ones are 0.31 r apart), cut to a cylinder
(default diameter 72 mm, the height set by --particles), no gravity. Every touching pair is bonded
(~3.8 bonds per sphere with the surface). The bottom lattice layer is fixed, the top layer moves up at
0.25 mm/s and the free spheres start on the matching uniform strain rate, so every bond is loaded in
slow tension from the first step; none breaks. Both codes use Cundall's local damping 0.08 and the
same dt (warpdem's automatic critical step, passed to YADE: it is below YADE's own P-wave estimate).

* warpdem: modified parallel bonds (normal, shear, bending and twisting) of Group CA via
  ``install_bonds``, plus the linear contacts; Warp's CPU backend runs kernels on one thread.
* YADE (Debian's ``yade``, installed here with apt-get if missing; not a project dependency):
  CohFrictMat (momentRotationLaw=True, cohesion 1e12 Pa), Ig2_Sphere_Sphere_ScGeom6D,
  Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(setCohesionNow=True),
  Law2_ScGeom6D_CohFrictPhys_CohesionMoment; ``yade -j N`` for N = 1, 2 (OpenMP threads). With
  --cpm also CpmMat + Law2_ScGeom_CpmPhys_Cpm. The YADE side is bench/yade_cylinder.py.

Each case prints one JSON line (bench "yade-compare"): code, model, threads, device "cpu", cpu_model,
nproc, particles, bonds, steps, dt, seconds_per_1000_steps, us_per_step, particle_steps_per_s and the
1-minute load average before and after the case, and ``other_processes_cores_busy``: the mean number
of cores that other processes kept busy during the case (build included), from /proc/stat minus this
run's own CPU time (the machine may be shared). A last line holds the
ratios (YADE time / warpdem time, each case's fastest repeat) and whether the speed issue's targets are
met: YADE 1 thread >= 3 x warpdem (1 thread), and warpdem faster than every YADE case.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

RADIUS = 1.33e-3  # m
SPEED = 2.5e-4  # m/s, the top layer (the paper's platen speed)
DAMPING = 0.08
YADE_DEFAULT_VERLET = 0.5  # InsertionSortCollider.verletDist = -0.5: half the smallest radius


def emit(record: dict, out) -> None:
    line = json.dumps(record)
    print(line, flush=True)
    if out is not None:
        out.write(line + "\n")
        out.flush()


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def cpu_snapshot() -> tuple[float, float, float]:
    """(wall s, machine-wide busy CPU s from /proc/stat, CPU s of this process and its waited children)."""
    busy = float("nan")
    try:
        with open("/proc/stat") as f:
            v = [float(x) for x in f.readline().split()[1:]]
        busy = (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")  # all but idle and iowait
    except (OSError, ValueError, IndexError):
        pass
    t = os.times()
    return time.perf_counter(), busy, t.user + t.system + t.children_user + t.children_system


def other_load(before, after) -> float:
    """Mean number of cores kept busy by *other* processes between two snapshots (contention)."""
    wall = after[0] - before[0]
    return round(((after[1] - before[1]) - (after[2] - before[2])) / wall, 2) if wall > 0 else float("nan")


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    except OSError:
        return ""


# -- YADE installation -------------------------------------------------------------------------------
def ensure_yade(out) -> str:
    """Path of the yade executable, installing Debian's package if missing; exits with a JSON line if
    it cannot."""
    found = shutil.which("yade")
    if found:
        return found
    if os.geteuid() == 0:
        prefix = []
    elif shutil.which("sudo") and subprocess.run(["sudo", "-n", "true"], capture_output=True).returncode == 0:
        prefix = ["sudo", "-n"]
    else:
        emit(
            {
                "bench": "yade-compare",
                "error": "yade is not installed and apt-get needs root (not root, no password-less sudo)",
            },
            out,
        )
        sys.exit(2)
    if not shutil.which("apt-get"):
        emit({"bench": "yade-compare", "error": "yade is not installed and there is no apt-get"}, out)
        sys.exit(2)
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    print(
        "installing yade (apt-get install -y --no-install-recommends yade) ...", file=sys.stderr, flush=True
    )
    install = prefix + ["apt-get", "install", "-y", "--no-install-recommends", "yade"]
    r = subprocess.run(install, env=env, capture_output=True, text=True)
    if r.returncode != 0:  # maybe a stale package list
        subprocess.run(prefix + ["apt-get", "update"], env=env, capture_output=True, text=True)
        r = subprocess.run(install, env=env, capture_output=True, text=True)
    found = shutil.which("yade")
    if r.returncode != 0 or not found:
        emit(
            {
                "bench": "yade-compare",
                "error": "apt-get install yade failed",
                "detail": (r.stderr or r.stdout)[-2000:],
            },
            out,
        )
        sys.exit(2)
    return found


# -- the scene ---------------------------------------------------------------------------------------
def bcc_cylinder(particles: int, diameter: float, radius: float = RADIUS):
    """Touching BCC lattice in a cylinder (axis z, base at z = 0) of about ``particles`` spheres.

    Returns (positions (n, 3) sorted by layer, group (n,) 0 free / 1 bottom layer / 2 top layer, height).
    """
    a = 4.0 * radius / math.sqrt(3.0)  # cube edge: body-diagonal neighbours touch
    inner = 0.5 * diameter - radius  # sphere centres within this radius
    n_xy = int(math.ceil(inner / a)) + 1
    grid = np.arange(-n_xy, n_xy + 1) * a
    layers = []
    for shift in (0.0, 0.5 * a):  # the two sublattices, alternate layers a/2 apart
        x, y = np.meshgrid(grid + shift, grid + shift, indexing="ij")
        xy = np.stack([x.ravel(), y.ravel()], 1)
        layers.append(xy[np.linalg.norm(xy, axis=1) <= inner + 1e-12])
    per_two = len(layers[0]) + len(layers[1])
    n_layers = max(3, int(round(2 * particles / per_two)))
    pos = []
    for k in range(n_layers):
        xy = layers[k % 2]
        z = radius + k * 0.5 * a
        pos.append(np.column_stack([xy, np.full(len(xy), z)]))
    group = np.concatenate(
        [np.full(len(p), 1 if k == 0 else 2 if k == n_layers - 1 else 0) for k, p in enumerate(pos)]
    )
    positions = np.concatenate(pos)
    height = positions[:, 2].max() + radius
    return positions, group.astype(np.int32), height


def warpdem_scene(positions, group, height):
    """(model, state) of the lattice in warpdem on the CPU: Group CA mortar, the outer layers kinematic,
    the free spheres on the uniform strain rate, every touching pair bonded."""
    from warpdem import MORTAR_CA, ModelBuilder, Phase
    from warpdem.bond_params import BOND_CA
    from warpdem.bonds import install_bonds

    builder = ModelBuilder(gravity=(0.0, 0.0, 0.0))
    mortar = builder.add_material(MORTAR_CA)
    for g in (1, 0, 2):  # lattice order: bottom layer, free spheres, top layer (groups are contiguous)
        sel = group == g
        v = np.zeros((int(sel.sum()), 3))
        v[:, 2] = SPEED * positions[sel, 2] / height if g == 0 else (SPEED if g == 2 else 0.0)
        builder.add_spheres(
            positions[sel], RADIUS, mortar, velocities=v, phase=Phase.MORTAR, kinematic=g != 0
        )
    model = builder.finalize("cpu")
    state = model.state()
    install_bonds(model, state, BOND_CA, seed=1)  # every touching pair (gap <= 1e-8 m)
    return model, state


def warpdem_case(positions, group, height, steps: int, warmup: int) -> dict:
    import warp as wp

    wp.config.quiet = True
    from benchlib import time_steps

    from warpdem.solver import Solver

    wp.init()
    t0 = time.perf_counter()
    model, state = warpdem_scene(positions, group, height)
    solver = Solver(model, damping=DAMPING)
    build_seconds = time.perf_counter() - t0
    seconds = time_steps(solver, state, "cpu", warmup, steps)
    counts = solver.bond_counts(state)
    return {
        "model": "MPB (Group CA), linear contacts",
        "threads": 1,
        "threads_note": "Warp's CPU backend runs each kernel on one thread",
        "particles": model.particle_count,
        "bonds": model.bonds.count,
        "bonds_broken": int(counts["broken"]),
        "contacts": solver.contact_count(state),
        "steps": steps,
        "warmup": warmup,
        "dt": float(state.dt.numpy()[0]),
        "seconds": seconds,
        "build_seconds": build_seconds,
        "graph": solver.use_graph,
        "precision": "float64",
        "warp_version": wp.config.version,
    }


def yade_case(
    yade: str,
    threads: int,
    model: str,
    lattice_file: str,
    height: float,
    dt: float,
    steps: int,
    warmup: int,
    workdir: str,
    verlet_dist: float | None,
) -> dict:
    from warpdem import MORTAR_CA

    cfg = {
        "lattice": lattice_file,
        "model": model,
        "height": height,
        "speed": SPEED,
        "dt": dt,
        "damping": DAMPING,
        "youngs_modulus": MORTAR_CA.youngs_modulus,
        "poisson_ratio": MORTAR_CA.poisson_ratio,
        "density": MORTAR_CA.density,
        "friction": MORTAR_CA.friction,
        "steps": steps,
        "warmup": warmup,
        "verlet_dist": verlet_dist,
    }
    cfg_file = os.path.join(workdir, f"yade_{model}_{threads}.json")
    with open(cfg_file, "w") as f:
        json.dump(cfg, f)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    cmd = [yade, "-j", str(threads), "-n", "-x", os.path.join(HERE, "yade_cylinder.py"), cfg_file]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=workdir)
    with open(os.path.join(workdir, f"yade_{model}_{threads}.log"), "w") as f:
        f.write(r.stdout + "\n--- stderr ---\n" + r.stderr)
    for line in r.stdout.splitlines():
        if line.startswith("YADE_RESULT "):
            return json.loads(line[len("YADE_RESULT ") :])
    raise RuntimeError(
        f"yade -j {threads} ({model}) gave no result (rc {r.returncode}):\n"
        + (r.stdout[-3000:] + "\n" + r.stderr[-3000:])
    )


def record(code: str, res: dict, common: dict, before: list, after: list, snaps) -> dict:
    seconds, steps, n = res.pop("seconds"), res["steps"], res["particles"]
    return {
        "bench": "yade-compare",
        "code": code,
        **{k: res.pop(k) for k in ("model", "threads")},
        "device": "cpu",
        **common,
        **{k: res.pop(k) for k in ("particles", "bonds", "steps", "dt")},
        "seconds_per_1000_steps": seconds / steps * 1000.0,
        "us_per_step": seconds / steps * 1e6,
        "particle_steps_per_s": n * steps / seconds,
        "load_before": before,
        "load_after": after,
        "other_processes_cores_busy": other_load(*snaps),
        **res,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--particles", type=int, default=40_000, help="about this many spheres")
    parser.add_argument(
        "--diameter", type=float, default=None, help="cylinder diameter [m] (0.072; smoke 0.03)"
    )
    parser.add_argument("--steps", type=int, default=None, help="timed steps (1000; smoke 100)")
    parser.add_argument("--warmup", type=int, default=None, help="untimed steps first (100; smoke 20)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="YADE thread counts")
    parser.add_argument("--cpm", action="store_true", help="also time YADE's CPM concrete model")
    parser.add_argument("--smoke", action="store_true", help="~3000 spheres, 100 steps")
    parser.add_argument(
        "--verlet-dist",
        type=float,
        nargs="+",
        default=None,
        help="YADE InsertionSortCollider verletDist as multiples of the radius, one YADE "
        "configuration each (default: YADE's own, 0.5; 0.1 gives YADE warpdem's candidate "
        "reach, 2r + 0.2r)",
    )
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="rounds of all cases; the summary takes each case's fastest round",
    )
    parser.add_argument("--out", default=None, help="also append the JSON lines to this file")
    args = parser.parse_args()
    if args.smoke and args.particles == 40_000:
        args.particles = 3000
    diameter = args.diameter or (0.03 if args.smoke else 0.072)
    steps = args.steps or (100 if args.smoke else 1000)
    warmup = args.warmup if args.warmup is not None else (20 if args.smoke else 100)
    out = open(args.out, "w") if args.out else None

    yade = ensure_yade(out)
    yade_version = subprocess.run(
        ["dpkg-query", "-W", "-f=${Version}", "yade"], capture_output=True, text=True
    ).stdout.strip()
    common = {"cpu_model": cpu_model(), "nproc": os.cpu_count()}
    emit(
        {
            "bench": "yade-compare",
            "environment": True,
            **common,
            "uptime_before": uptime(),
            "yade": yade,
            "yade_package": yade_version,
            "python": platform.python_version(),
        },
        out,
    )

    positions, group, height = bcc_cylinder(args.particles, diameter)
    workdir = tempfile.mkdtemp(prefix="yade_compare_")
    lattice_file = os.path.join(workdir, "lattice.npz")
    np.savez(lattice_file, positions=positions, radius=RADIUS, group=group)
    scene = {"diameter": diameter, "height": height, "lattice": "bcc, touching", "radius": RADIUS}

    results: dict = {}
    models = ["cohfrict"] + (["cpm"] if args.cpm else [])
    verlets = args.verlet_dist or [None]
    configs = [(m, vd) for vd in verlets for m in models]
    dt = None
    for rep in range(args.repeat):  # rounds of all cases, so that contention spreads over them alike
        before, snap = load(), cpu_snapshot()
        with contextlib.redirect_stdout(sys.stderr):  # Warp's banner and module messages stay off the JSON
            wd = warpdem_case(positions, group, height, steps, warmup)
        rec = record("warpdem", wd, common, before, load(), (snap, cpu_snapshot()))
        rec["repeat"] = rep
        rec["scene"] = scene
        emit(rec, out)
        results.setdefault(("warpdem", "mpb", 1), []).append(rec)
        dt = dt or rec["dt"]  # YADE gets warpdem's automatic step of the first round
        for model, vd in configs:
            for threads in args.threads:
                before, snap = load(), cpu_snapshot()
                res = yade_case(yade, threads, model, lattice_file, height, dt, steps, warmup, workdir, vd)
                rec = record("yade", res, common, before, load(), (snap, cpu_snapshot()))
                rec["repeat"] = rep
                rec["verlet_dist_radii"] = vd if vd is not None else YADE_DEFAULT_VERLET
                rec["yade_package"] = yade_version
                emit(rec, out)
                results.setdefault(("yade", model, threads, vd), []).append(rec)

    def best(key) -> float:  # the fastest repeat: the least disturbed by other processes
        return min(r["seconds_per_1000_steps"] for r in results[key])

    w = best(("warpdem", "mpb", 1))
    summary = {
        "bench": "yade-compare",
        "summary": True,
        "repeats": args.repeat,
        "statistic": "fastest of the repeats per case",
        "warpdem_seconds_per_1000_steps": w,
        "warpdem_threads": 1,
    }

    def label(model, threads, vd) -> str:
        return f"yade_{model}_{threads}t" + (f"_verlet{vd:g}" if vd is not None else "")

    for model, vd in configs:
        for threads in args.threads:
            y = best(("yade", model, threads, vd))
            summary[label(model, threads, vd) + "_seconds_per_1000_steps"] = y
            summary["ratio_" + label(model, threads, vd) + "_over_warpdem"] = y / w
    coh = {
        label("cohfrict", t, vd): best(("yade", "cohfrict", t, vd)) for t in args.threads for vd in verlets
    }
    every = {label(m, t, vd): best(("yade", m, t, vd)) for m, vd in configs for t in args.threads}
    if 1 in args.threads:
        one = min(best(("yade", "cohfrict", 1, vd)) for vd in verlets)  # YADE's best 1-thread setting
        summary["ratio_best_yade_cohfrict_1t_over_warpdem"] = one / w
        summary["target_3x_at_equal_threads_1"] = one / w >= 3.0
    fastest = min(every, key=every.get)
    summary["best_yade_cohfrict"] = min(coh, key=coh.get)
    summary["ratio_best_yade_cohfrict_over_warpdem"] = min(coh.values()) / w
    summary["best_yade_any_model"] = fastest
    summary["ratio_best_yade_any_model_over_warpdem"] = every[fastest] / w
    summary["target_faster_than_best_yade"] = every[fastest] > w
    summary["bonds_equal"] = len({r["bonds"] for recs in results.values() for r in recs}) == 1
    summary["uptime_after"] = uptime()
    emit(summary, out)
    if out is not None:
        out.close()
    shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
