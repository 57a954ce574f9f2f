"""YADE side of bench/yade_compare.py: the bonded cylinder, timed. Run by yade_compare.py as

    yade -j N -n -x bench/yade_cylinder.py CONFIG.json

CONFIG.json (written by yade_compare.py) names the lattice file (.npz: positions, radius, groups), the
material, dt, the loading speed, the steps and the model ("cohfrict": cohesive bonds with moments,
CohFrictMat + Law2_ScGeom6D_CohFrictPhys_CohesionMoment; "cpm": YADE's concrete model, no moments).
It prints one line "YADE_RESULT {json}" at the end; everything else it prints is for the log.

No output, recorders or checks run during the timed steps: only the four engines below.
"""

import json
import math
import os
import sys
import time

import numpy as np

cfg_path = [a for a in sys.argv[1:] if a.endswith(".json")]
if not cfg_path:
    raise SystemExit("usage: yade -j N -n -x yade_cylinder.py CONFIG.json")
cfg = json.load(open(cfg_path[0]))
lattice = np.load(cfg["lattice"])
pos = lattice["positions"]
radius = float(lattice["radius"])
group = lattice["group"]  # 0 free, 1 bottom (fixed), 2 top (pulled up)
model = cfg["model"]
speed = float(cfg["speed"])
height = float(cfg["height"])

t_build = time.time()
E, nu, rho = cfg["youngs_modulus"], cfg["poisson_ratio"], cfg["density"]
if model == "cohfrict":
    mat = O.materials.append(  # noqa: F821 (yade globals)
        CohFrictMat(  # noqa: F821
            young=E,
            poisson=nu,
            density=rho,
            frictionAngle=math.atan(cfg["friction"]),
            isCohesive=True,
            momentRotationLaw=True,
            normalCohesion=1e12,  # Pa, never reached: no bond breaks
            shearCohesion=1e12,
            alphaKr=2.0,
            alphaKtw=2.0,
        )
    )
    ig2 = Ig2_Sphere_Sphere_ScGeom6D(interactionDetectionFactor=1.01)  # noqa: F821
    ip2 = Ip2_CohFrictMat_CohFrictMat_CohFrictPhys(  # noqa: F821
        setCohesionNow=True, setCohesionOnNewContacts=False
    )
    law = Law2_ScGeom6D_CohFrictPhys_CohesionMoment(always_use_moment_law=True)  # noqa: F821
elif model == "cpm":
    mat = O.materials.append(  # noqa: F821
        CpmMat(  # noqa: F821
            young=E,
            poisson=nu,
            density=rho,
            frictionAngle=math.atan(cfg["friction"]),
            sigmaT=3.0e9,  # Pa, far above any stress reached: no damage
            epsCrackOnset=1.0e-1,
            relDuctility=30.0,
        )
    )
    ig2 = Ig2_Sphere_Sphere_ScGeom(interactionDetectionFactor=1.01)  # noqa: F821
    ip2 = Ip2_CpmMat_CpmMat_CpmPhys()  # noqa: F821
    law = Law2_ScGeom_CpmPhys_Cpm()  # noqa: F821
else:
    raise SystemExit(f"model {model!r}; allowed: cohfrict, cpm")

bo1 = Bo1_Sphere_Aabb(aabbEnlargeFactor=1.01)  # noqa: F821
collider = InsertionSortCollider([bo1])  # noqa: F821
if cfg.get("verlet_dist") is not None:  # a multiple of the radius (YADE's default: 0.5)
    collider.verletDist = float(cfg["verlet_dist"]) * radius
bodies = []
for k in range(len(pos)):
    b = sphere(tuple(pos[k]), radius, material=mat)  # noqa: F821
    g = int(group[k])
    if g == 0:
        b.state.vel = (0.0, 0.0, speed * (pos[k][2] / height))  # homogeneous strain rate from the start
    else:
        b.state.blockedDOFs = "xyzXYZ"
        b.state.vel = (0.0, 0.0, speed if g == 2 else 0.0)
    bodies.append(b)
O.bodies.append(bodies)  # noqa: F821
O.engines = [  # noqa: F821
    ForceResetter(),  # noqa: F821
    collider,
    InteractionLoop([ig2], [ip2], [law]),  # noqa: F821
    NewtonIntegrator(damping=float(cfg["damping"]), gravity=(0, 0, 0)),  # noqa: F821
]
critical = PWaveTimeStep()  # noqa: F821
O.dt = float(cfg["dt"]) if cfg["dt"] else 0.5 * critical  # noqa: F821
O.step()  # noqa: F821 - bonds every pair within 1.01 x (r1 + r2) (the lattice's touching pairs)
bo1.aabbEnlargeFactor = -1.0
ig2.interactionDetectionFactor = -1.0


def count_bonds():
    n = 0
    for i in O.interactions:  # noqa: F821
        if not i.isReal:
            continue
        if model == "cohfrict":
            n += bool(i.phys.cohesionBroken) is False
        else:
            n += 1  # CPM: every real interaction is a cohesive link until fully damaged and removed
    return n


bonds = count_bonds()
# YADE's own stiffness-based critical step (no safety factor) for the record, from one untimed step with
# GlobalStiffnessTimeStepper; then the stepper is removed and the configured dt restored.
gst = GlobalStiffnessTimeStepper(timestepSafetyCoefficient=1.0, timeStepUpdateInterval=1)  # noqa: F821
O.engines = O.engines[:1] + [gst] + O.engines[1:]  # noqa: F821
O.step()  # noqa: F821
gst_dt = float(O.dt)  # noqa: F821
O.engines = [e for e in O.engines if not isinstance(e, GlobalStiffnessTimeStepper)]  # noqa: F821
O.dt = float(cfg["dt"]) if cfg["dt"] else 0.5 * critical  # noqa: F821
build_seconds = time.time() - t_build
O.run(int(cfg["warmup"]), True)  # noqa: F821
start = time.time()
O.run(int(cfg["steps"]), True)  # noqa: F821 - the timed steps
seconds = time.time() - start
bonds_after = count_bonds()
broken = bonds - bonds_after
if model == "cpm":
    damaged = sum(1 for i in O.interactions if i.isReal and i.phys.omega > 0.0)  # noqa: F821
else:
    damaged = broken
top = [k for k in range(len(pos)) if group[k] == 2]
top_force = sum(O.forces.f(k)[2] for k in top)  # noqa: F821
result = {
    "model": model,
    "threads": int(O.numThreads),  # noqa: F821
    "particles": len(O.bodies),  # noqa: F821
    "bonds": bonds,
    "bonds_broken": broken,
    "bonds_damaged": damaged,
    "interactions_real": sum(1 for i in O.interactions if i.isReal),  # noqa: F821
    "steps": int(cfg["steps"]),
    "warmup": int(cfg["warmup"]),
    "dt": float(O.dt),  # noqa: F821
    "pwave_dt": float(critical),
    "global_stiffness_dt": gst_dt,
    "seconds": seconds,
    "build_seconds": build_seconds,
    "top_force_z": float(top_force),
    "verlet_dist": float(collider.verletDist),
    "yade_version": version,  # noqa: F821
}
print("YADE_RESULT " + json.dumps(result), flush=True)
os._exit(0)  # no teardown of 150k interactions
