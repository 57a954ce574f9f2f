"""The loading run: advance, measure, record, checkpoint, stop (docs/spec.md §7; issue 5).

A :class:`LoadingRun` owns one test on one specimen. Everything it knows goes into ``DIR/results.h5``:

* ``/checkpoint``: Model + State + solver options (the format of :mod:`warpdem.record`), so the run can
  be resumed (``LoadingRun.resume``) and the final state inspected;
* ``/series``: one row per measurement (columns of :meth:`PlatenGauge.measure`, bonds by state,
  cumulative cracks by mode and class);
* ``/cracks``: every crack event (fields of :data:`warpdem.events.EVENT_FIELDS`);
* ``/frames``: particle displacements (float32, from the start of loading) every ``frame_strain``
  of strain, for the figures and the USD stage;
* ``/run`` attributes: options, specimen facts, progress (peak so far, wall seconds, status) as JSON.

The file is rewritten atomically (built in memory, written to a temp file, fsync, rename) every
``checkpoint_seconds`` and at the end, so a kill at any moment leaves the previous complete file, and a
failed write (disk full, read-only) raises :class:`~warpdem.record.OutputError` with the previous file
kept. Ctrl-C and SIGTERM (schedulers, ``timeout``, container stops) are deferred to the next
measurement: the run then writes the file and stops with status ``interrupted``; a second signal aborts
at once, leaving the last complete file.

**Quasi-static guard.** A result is only worth reporting if the test stayed quasi-static. The run bounds
the strain between two measurements by :data:`MAX_MEASURE_STRAIN` (the interval is refined
automatically when the timestep or the platen speed would exceed it; a run in which a single solver
block exceeds it at the start is refused with :class:`NotQuasiStatic`, and one whose timestep grows that
far during the run stops there as ``not quasi-static``, its series kept), and at the end checks the
series with :func:`warpdem.analysis.quasi_static_check` (kinetic energy against the work, platen
imbalance, samples to the peak). A run that fails ends with status ``not quasi-static`` and the reasons
in ``stop_reason``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import time
from pathlib import Path

import h5py
import numpy as np

from ..analysis import quasi_static_check
from ..events import EVENT_FIELDS
from ..record import load_checkpoint, save_checkpoint
from ..solver import SimulationError, Solver, SolverOptions
from ..validation import ValidationError
from .protocol import (
    MIN_MEASURE_EVERY,
    LoadingOptions,
    PlatenGauge,
    escaped_particles,
    loading_solver_options,
    prepare_specimen,
)

SERIES_COLUMNS = (
    "step", "time", "strain", "strain_platen", "stress", "stress_top", "stress_bottom",
    "kinetic_energy", "unbalanced_force_ratio", "platen_imbalance", "contacts_bottom", "contacts_top",
    "bonds_intact", "bonds_residual", "bonds_broken",
    "cracks_total", "cracks_tensile", "cracks_compressive", "cracks_shear",
    "cracks_mortar", "cracks_itz", "cracks_wall",
)  # fmt: skip
MODE_COLUMNS = ("cracks_tensile", "cracks_compressive", "cracks_shear")  # event mode 0, 1, 2
CLASS_COLUMNS = ("cracks_mortar", "cracks_itz", "cracks_wall")  # event contact_class 0, 1, 2
RESULTS_FILE = "results.h5"
#: The most strain between two measurements [-]: 1/20 of the CA peak strains (1.2e-4 tension, 1.5e-3
#: compression). Near the peak the curve is flat, so samples 5 % of ε_p apart miss the peak stress by
#: well under 1 % (a parabola: (2.5 %)^2) and place its strain within 2.5 %, and the crack propagation
#: point gets 20 samples to be fitted on. The automatic interval (``measure_strain``) is 1/120-1/150 of
#: this at the paper's rates; a high --rate-factor or --mass-scale used to give 2 to 8 samples in all.
MAX_MEASURE_STRAIN = {"tension": 6.0e-6, "compression": 7.5e-5,
                      # the mortar short-beam test (plate displacement / height): 1/20 of its peak, 3.5e-3 to
                      # 4.2e-3 measured (docs/results/mortar_rate_cpu.jsonl)
                      "shear": 1.5e-4}  # fmt: skip


def max_measure_strain(options) -> float:
    """The quasi-static guard's bound on the strain between measurements of a run with ``options``
    (a LoadingOptions, or its dict as results.h5 keeps it)."""
    get = options.get if isinstance(options, dict) else lambda k, d=None: getattr(options, k, d)
    own = get("max_measure_strain", None)
    return MAX_MEASURE_STRAIN[get("test")] if own is None else float(own)


#: The signals that stop a run at its next measurement (a second one aborts at once).
STOP_SIGNALS = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}


class NotQuasiStatic(ValidationError):
    """The requested loading cannot be measured quasi-statically (one solver block strains the specimen
    more than MAX_MEASURE_STRAIN)."""


def _json_default(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


class LoadingRun:
    """One uniaxial test (see the module docstring).

    Args:
        model, state: a built specimen (``build_specimen`` or a specimen file); modified in place
            (platen bonds or friction, platen velocities) unless ``prepared`` is given.
        options: :class:`LoadingOptions`.
        out_dir: folder of ``results.h5``.
        solver_options: :class:`SolverOptions` of the run (default: :func:`loading_solver_options`, the
            loading tests' frequency timestep).
        meta: facts to keep with the results (preset, scale, seed, specimen file, ...).
        checkpoint_seconds: wall time between rewrites of ``results.h5``.
        frame_strain: strain between displacement frames; ``None``: 1e-5 tension, 1e-4 compression.
    """

    def __init__(
        self,
        model,
        state,
        options: LoadingOptions,
        out_dir,
        solver_options: SolverOptions | None = None,
        meta: dict | None = None,
        checkpoint_seconds: float = 180.0,
        frame_strain: float | None = None,
        prepared: dict | None = None,
    ):
        self.model, self.state, self.options = model, state, options
        self.out_dir = Path(out_dir)
        self.meta = dict(meta or {})
        self.checkpoint_seconds = float(checkpoint_seconds)
        self.frame_strain = frame_strain or (1e-5 if options.test == "tension" else 1e-4)
        self.specimen = prepared if prepared is not None else prepare_specimen(model, state, options)
        self.solver_options = solver_options or loading_solver_options()
        # Escaped particles (LoadingOptions.ignore_escaped): the radius is the specimen's, fixed when it was
        # prepared, and kept by a resume (it is in both the specimen facts and the saved solver options).
        escape = self.specimen.get("escape_radius_m")
        if escape is not None and self.solver_options.escape_radius is None:
            self.solver_options = dataclasses.replace(self.solver_options, escape_radius=escape)
        if options.measure_every is not None and options.measure_every % self.solver_options.steps_per_block:
            raise ValueError(
                f"measure_every = {options.measure_every} must be a multiple of steps_per_block = "
                f"{self.solver_options.steps_per_block}"
            )
        self.solver = Solver(model, self.solver_options)
        self.gauge = PlatenGauge(
            model, options.test, self.specimen["platen_bottom"], self.specimen["platen_top"],
            self.specimen["area_m2"],
        )  # fmt: skip
        self.series = {name: [] for name in SERIES_COLUMNS}
        self.cracks = {name: [] for name in EVENT_FIELDS}
        self.frames = {"step": [], "strain": [], "displacement": []}
        self.x_start = state.particle_x.numpy().copy()
        self.progress = {
            "status": "running", "stop_reason": "", "wall_seconds": 0.0, "peak_stress": -math.inf,
            "peak_strain": 0.0, "start_step": int(state.step),
            "last_frame_strain": -math.inf,
        }  # fmt: skip
        self._interrupted = ""  # the name of the signal that asked the run to stop
        #: The last measurement's record (PlatenGauge.reading) while nothing advanced the state since: the
        #: step and timestep come from it instead of device reads. None: read the device.
        self._reading = None
        #: Solver counters of the processes before a resume (set by resume(); this process's solver
        #: counts from zero, also across several run() calls).
        self._counter_base: dict = {}
        #: A maximum counts as the peak only above this stress [Pa]: options.peak_floor_fraction of the mortar
        #: bond tensile strength (seating at the start of a compression test wobbles around 0.01 MPa).
        self.peak_floor = options.peak_floor_fraction * float(model.bonds.bond_model.tensile_strength)
        self.progress["peak_floor"] = self.peak_floor

    # -- running -----------------------------------------------------------------------------------
    def run(self, progress: bool = True) -> dict:
        """Run to the stop rule (or Ctrl-C, or instability); write ``results.h5``; return ``progress``."""
        from tqdm.auto import tqdm

        self.out_dir.mkdir(parents=True, exist_ok=True)
        # The neighbour list must know the bonds (tension adds platen bonds) before the first gauge reading.
        self.solver.prepare(self.state)
        self._reading = None  # prepare() may set the timestep
        if not self.series["step"]:
            self._measure()  # the unloaded state: H0, zero strain
        opts = self.options
        measure_every = self.measure_every()
        bar = tqdm(
            total=self._estimated_steps(), desc=opts.test, unit="step", disable=not progress, mininterval=0.5
        )
        bar.update(int(self.state.step) - self.progress["start_step"])
        previous_handlers = {sig: signal.signal(sig, self._on_interrupt) for sig in STOP_SIGNALS}

        def restore_handlers():
            for sig, handler in previous_handlers.items():
                signal.signal(sig, handler)

        t_wall, t_saved = time.perf_counter(), time.perf_counter()
        wall_before = self.progress["wall_seconds"]
        try:
            while True:
                reason = self._stop_reason()
                if reason:
                    self.progress.update(status="finished", stop_reason=reason)
                    break
                if self._interrupted:
                    reason = f"interrupted ({self._interrupted})"
                    self.progress.update(status="interrupted", stop_reason=reason)
                    break
                t0 = time.perf_counter()
                self._reading = None
                try:
                    # Between two measurements nothing writes the state (the measurement only reads it):
                    # the solver takes step, dt and the rebuild flag from its last block report.
                    self.solver.advance(self.state, measure_every, unchanged=True)
                except SimulationError as exc:
                    self.progress.update(status="unstable", stop_reason=str(exc))
                    break
                t1 = time.perf_counter()
                row = self._measure()
                outgrown = None
                try:
                    measure_every = self._refine_interval()
                except NotQuasiStatic as exc:
                    # The timestep grew until one block strains the specimen beyond the measurement
                    # bound: the numbers from here on could not be trusted, but those so far are kept,
                    # judged and written like any other run's (exit 3), not lost to an error.
                    outgrown = str(exc)
                self._add_time("advance", t1 - t0)
                self._add_time("measure", time.perf_counter() - t1)
                if outgrown:
                    self.progress.update(status="not quasi-static", stop_reason=outgrown)
                    break
                bar.total = max(bar.n + measure_every, self._estimated_steps())
                bar.update(measure_every)
                stress_mpa, cracks = row["stress"] / 1e6, int(row["cracks_total"])
                bar.set_postfix_str(f"ε {row['strain']:.3e}  σ {stress_mpa:.2f} MPa  cracks {cracks}")
                self.progress["wall_seconds"] = wall_before + time.perf_counter() - t_wall
                if time.perf_counter() - t_saved > self.checkpoint_seconds:
                    t_write = time.perf_counter()
                    self.write()
                    self._add_time("checkpoint", time.perf_counter() - t_write)
                    t_saved = time.perf_counter()
        except BaseException:
            # An exception in the middle of a block (a second Ctrl-C, an error): the state is not at a
            # measurement and its crack events are not drained, so the last complete results.h5 is kept.
            restore_handlers()
            bar.close()
            raise
        restore_handlers()
        bar.close()
        self.progress["wall_seconds"] = wall_before + time.perf_counter() - t_wall
        if self.frames["step"] and self.frames["step"][-1] != int(self.state.step):
            # The state the run stopped at, outside the frame schedule: resume() drops it again, so that
            # a resumed run's frames fall at the same steps as an uninterrupted run's.
            scheduled = self.progress["last_frame_strain"]
            self._append_frame(self.series["strain"][-1])
            self.progress.update(last_frame_strain=scheduled, stop_frame=True)
        self._judge()
        self.write()
        return self.progress

    def quasi_static(self) -> dict:
        """:func:`warpdem.analysis.quasi_static_check` of the series so far."""
        series, _ = self.arrays()
        volume = float(self.specimen["area_m2"]) * float(self.gauge.h0 or 0.0)
        return quasi_static_check(series, volume, max_measure_strain(self.options), self.peak_floor,
                                  self.options.peak_drop)  # fmt: skip

    def _judge(self) -> None:
        """The quasi-static verdict into ``progress``; a finished run that fails it ends as
        ``not quasi-static`` (its numbers cannot be trusted), with the reasons in ``stop_reason``."""
        check = self.quasi_static()
        self.progress["quasi_static"] = check
        if self.progress["status"] == "finished" and not check["ok"]:
            self.progress.update(
                status="not quasi-static",
                stop_reason=f"not quasi-static: {'; '.join(check['failures'])} (stopped at "
                f"{self.progress['stop_reason']})",
            )

    def measure_every(self) -> int:
        """Steps between measurements: ``options.measure_every``, or (automatic) the steps that strain the
        specimen by ``options.strain_per_measurement`` at the first timestep, in whole solver blocks and
        at least MIN_MEASURE_EVERY. Fixed at the first call and kept in ``progress`` so a resumed run
        measures at the same steps. Needs the timestep (after ``solver.prepare``).

        The automatic interval is also at most the steps of :data:`MAX_MEASURE_STRAIN` (the floor of
        MIN_MEASURE_EVERY steps gives way to it), and :meth:`_refine_interval` shortens it during the run
        if the timestep grows.

        Raises:
            NotQuasiStatic: one solver block already strains the specimen beyond MAX_MEASURE_STRAIN.
        """
        if "measure_every" not in self.progress:
            block = self.solver_options.steps_per_block
            every = self.options.measure_every
            if every is None:
                # The gauge's H0 is set by the first measurement (the unloaded state), dt by prepare().
                dt = float(self.state.dt.numpy()[0])
                if self.gauge.h0 is None or not dt > 0.0:
                    raise RuntimeError(
                        "measure_every(): the automatic interval needs the first measurement and the "
                        "timestep; call it after run() has started"
                    )
                strain_per_step = 2.0 * self.options.speed / self.gauge.h0 * dt
                bound = max_measure_strain(self.options) / strain_per_step  # steps
                every = max(self.options.strain_per_measurement / strain_per_step, MIN_MEASURE_EVERY)
                every = block * math.ceil(every / block)
                if every > bound:
                    every = block * math.floor(bound / block)
                self._require_block_fits(strain_per_step)
                self.progress["measure_every_dt"] = dt  # the timestep it was computed from [s]
            self.progress["measure_every"] = int(every)
        return int(self.progress["measure_every"])

    def _strain_per_step(self) -> float:
        """Platen strain per step at the current timestep (2 v / H0 x dt)."""
        return 2.0 * self.options.speed / self.gauge.h0 * self._clock()[1]

    def _clock(self) -> tuple[int, float]:
        """(step, dt [s]) of the state now: from the last measurement's record while nothing advanced the
        state since (no device read), else read from the device."""
        if self._reading is not None:
            return self._reading.step, self._reading.dt
        return int(self.state.step), float(self.state.dt.numpy()[0])

    def _require_block_fits(self, strain_per_step: float) -> None:
        block = self.solver_options.steps_per_block
        limit = max_measure_strain(self.options)
        if block * strain_per_step > limit:
            raise NotQuasiStatic(
                f"not quasi-static: one solver block ({block} steps) strains the specimen by "
                f"{block * strain_per_step:.2e} at platen speed {self.options.speed:.3g} m/s (rate factor "
                f"{self.options.rate_factor:g}, mass scale {self.options.mass_scale:g}); allowed: at most "
                f"{limit:g} between measurements; lower the rate factor or the mass scale"
            )

    def _refine_interval(self) -> int:
        """After a measurement: if the automatic interval would now strain the specimen by more than
        MAX_MEASURE_STRAIN (the timestep grew), shorten it to whole blocks that do not, and keep the new
        value in ``progress`` (a resumed run goes on with it, so it measures at the same steps).
        An interval the user fixed (``options.measure_every``) is left alone; the end-of-run check
        reports it if it was too long."""
        every = self.measure_every()
        if self.options.measure_every is not None:
            return every
        strain_per_step = self._strain_per_step()
        limit = max_measure_strain(self.options)
        if every * strain_per_step <= limit:
            return every
        self._require_block_fits(strain_per_step)
        block = self.solver_options.steps_per_block
        every = block * math.floor(limit / strain_per_step / block)
        self.progress["measure_every"] = int(every)
        self.progress.setdefault("interval_refinements", []).append([self._clock()[0], int(every)])
        return int(every)

    def _add_time(self, phase: str, seconds: float) -> None:
        """Accumulate wall time [s] by phase in ``progress["timing"]``, which summary.json reports:
        advance = the solver's steps, measure = gauge, crack drain and frames, checkpoint = the periodic
        results.h5 writes."""
        timing = self.progress.setdefault("timing", {})
        timing[f"{phase}_seconds"] = timing.get(f"{phase}_seconds", 0.0) + seconds

    def _update_counters(self) -> None:
        """The solver's counters (blocks, replayed blocks, graph captures, rebuilds) into
        ``progress["timing"]``, on top of what the processes before a resume counted. Called when
        results.h5 is written (the only place they are read from), not at every measurement: the
        rebuild count is a device read."""
        timing = self.progress.setdefault("timing", {})
        counters = dict(self.solver.stats, rebuilds=self.solver.rebuild_count)
        for name, value in counters.items():
            timing[name] = self._counter_base.get(name, 0) + int(value)
        # The pair buffer's size (one pair-kernel thread per slot): it grows as broken bonds become contacts.
        timing["pair_capacity"] = int(self.state.pair_capacity)
        # Unstable blocks redone at half the step, those of the processes before a resume included.
        self.progress["recoveries"] = [dict(r) for r in self.solver.recovery.records]
        # Particles thrown off the specimen that no longer interact (LoadingOptions.ignore_escaped).
        radius = self.solver_options.escape_radius
        timing["escaped_particles"] = escaped_particles(self.model, self.state, radius)

    def _on_interrupt(self, signum, frame):
        if self._interrupted:
            raise KeyboardInterrupt
        self._interrupted = STOP_SIGNALS.get(signum, "signal") if signum is not None else "Ctrl-C"

    def _stop_reason(self) -> str:
        opts, p = self.options, self.progress
        if not self.series["strain"]:
            return ""
        strain, stress = self.series["strain"][-1], self.series["stress"][-1]
        # The peak counts once the stress has dropped below peak_drop of it (and the maximum is above the
        # floor); the rule needs the strain
        # to pass stop_strain_factor x the strain at the maximum, which a still-rising curve never does.
        if (
            p["peak_stress"] > self.peak_floor
            and p["peak_strain"] > 0
            and stress < opts.peak_drop * p["peak_stress"]
            and strain >= opts.stop_strain_factor * p["peak_strain"]
        ):
            return f"{opts.stop_strain_factor:g} x peak strain"
        if strain >= opts.strain_cap:
            return f"strain cap {opts.strain_cap:g}"
        if opts.max_steps is not None and self._clock()[0] - p["start_step"] >= opts.max_steps:
            return f"max_steps {opts.max_steps}"
        return ""

    def _estimated_steps(self) -> int:
        """Steps to the expected stop, for the progress bar: strain rate from the platen speed."""
        p = self.progress
        h0 = self.gauge.h0 or 0.1
        rate = 2.0 * self.options.speed / h0  # strain per second
        dt = self._clock()[1] or 1e-8
        target = self.options.stop_strain_factor * max(p["peak_strain"], 1.2e-4 if self.options.test ==
                                                       "tension" else 1.5e-3)  # fmt: skip
        target = min(target, self.options.strain_cap)
        return int(target / rate / dt)

    def _measure(self) -> dict:
        """One row of the series, from one device read (the gauge's measurement record; the crack
        events were drained after each block)."""
        row = self.gauge.measure(self.solver, self.state)
        self._reading = self.gauge.reading
        events = self.solver.crack_events(clear=True)
        for name in EVENT_FIELDS:
            self.cracks[name].append(events[name])
        counts = self._without_platen_contacts(dict(self._reading.bond_counts))
        row.update(
            bonds_intact=counts["intact"], bonds_residual=counts["residual"], bonds_broken=counts["broken"]
        )
        previous = {c: (self.series[c][-1] if self.series[c] else 0.0) for c in SERIES_COLUMNS}
        row["cracks_total"] = previous["cracks_total"] + len(events["mode"])
        for k, column in enumerate(MODE_COLUMNS):
            row[column] = previous[column] + int(np.count_nonzero(events["mode"] == k))
        for k, column in enumerate(CLASS_COLUMNS):
            row[column] = previous[column] + int(np.count_nonzero(events["contact_class"] == k))
        for name in SERIES_COLUMNS:
            self.series[name].append(float(row[name]))
        p = self.progress
        if row["stress"] > p["peak_stress"]:
            p["peak_stress"], p["peak_strain"] = row["stress"], row["strain"]
        if row["strain"] - p["last_frame_strain"] >= self.frame_strain or len(self.frames["step"]) == 0:
            self._append_frame(row["strain"])
        return row

    def _append_frame(self, strain: float) -> None:
        self.frames["step"].append(self._clock()[0])
        self.frames["strain"].append(strain)
        self.frames["displacement"].append((self.state.particle_x.numpy() - self.x_start).astype(np.float32))
        self.progress["last_frame_strain"] = strain

    def bond_counts(self) -> dict:
        """Bonds by state, without the platen contacts that compression installs as failed bonds."""
        return self._without_platen_contacts(self.solver.bond_counts(self.state))

    def _without_platen_contacts(self, counts: dict) -> dict:
        counts["broken"] -= int(self.specimen.get("platen_contacts_preset", 0))
        return counts

    # -- records -----------------------------------------------------------------------------------
    def arrays(self) -> tuple[dict, dict]:
        """(series, cracks) as numpy arrays."""
        series = {name: np.asarray(values, dtype=float) for name, values in self.series.items()}
        cracks = {}
        for name, chunks in self.cracks.items():
            cracks[name] = (
                np.concatenate(chunks)
                if chunks
                else np.zeros((0, 3) if name in ("position", "normal") else 0)
            )
        return series, cracks

    def write(self) -> Path:
        """Rewrite ``results.h5`` atomically with everything so far."""
        self._update_counters()
        series, cracks = self.arrays()
        frames = self.frames

        def write_run(f: h5py.File) -> None:
            run = f.create_group("run")
            run.attrs["options"] = json.dumps(dataclasses.asdict(self.options))
            run.attrs["meta"] = json.dumps(self.meta, default=_json_default)
            run.attrs["specimen"] = json.dumps(self.specimen, default=_json_default)
            run.attrs["progress"] = json.dumps(self.progress, default=_json_default)
            run.attrs["frame_strain"] = self.frame_strain
            run.attrs["checkpoint_seconds"] = self.checkpoint_seconds
            run.create_dataset("x_start", data=self.x_start)
            gauge = run.create_group("gauge")
            for name, value in self.gauge.state_dict().items():
                gauge.create_dataset(name, data=np.asarray(value if value is not None else np.nan))
            g = f.create_group("series")
            for name, values in series.items():
                g.create_dataset(name, data=values)
            g = f.create_group("cracks")
            for name, values in cracks.items():
                g.create_dataset(name, data=values)
            g = f.create_group("frames")
            g.create_dataset("step", data=np.asarray(frames["step"], dtype=np.int64))
            g.create_dataset("strain", data=np.asarray(frames["strain"], dtype=float))
            shape = (0, self.model.particle_count, 3)
            disp = np.stack(frames["displacement"]) if frames["displacement"] else np.zeros(shape, np.float32)
            g.create_dataset("displacement", data=disp, compression="gzip", compression_opts=1)

        path = self.out_dir / RESULTS_FILE
        save_checkpoint(path, self.model, self.state, self.solver_options, write_extra=write_run)
        return path

    @classmethod
    def resume(
        cls, out_dir, device=None, checkpoint_seconds: float | None = None, max_steps: int | None = None
    ) -> LoadingRun:
        """Continue the run whose ``results.h5`` is in ``out_dir`` from its last complete write.

        ``max_steps`` (loading steps from the start of the test, >= 1) replaces the saved limit, so a
        run stopped by it can be extended; ``None`` keeps the saved one. Every other option is the
        run's own."""
        path = Path(out_dir) / RESULTS_FILE
        if not path.exists():
            raise FileNotFoundError(f"--resume: no {RESULTS_FILE} in {os.fspath(out_dir)!r} to resume from")
        model, state, solver_options = load_checkpoint(path, device)
        with h5py.File(path, "r") as f:
            run = f["run"]
            # A file saved before the glue was an option was glued with bonds (the spring glue).
            options = LoadingOptions(**{"platen_glue": "spring", **json.loads(run.attrs["options"])})
            if max_steps is not None:
                options = dataclasses.replace(options, max_steps=int(max_steps))
            progress = json.loads(run.attrs["progress"])
            specimen = json.loads(run.attrs["specimen"])
            meta = json.loads(run.attrs["meta"])
            frame_strain = float(run.attrs["frame_strain"])
            saved_seconds = float(run.attrs["checkpoint_seconds"])
            x_start = run["x_start"][...]
            gauge = {name: run["gauge"][name][...] for name in run["gauge"]}
            series = {name: list(f["series"][name][...]) for name in SERIES_COLUMNS}
            cracks = {name: [f["cracks"][name][...]] for name in EVENT_FIELDS}
            frames = {
                "step": list(f["frames/step"][...]),
                "strain": list(f["frames/strain"][...]),
                "displacement": list(f["frames/displacement"][...]),
            }
        if progress["status"] == "unstable":
            raise RuntimeError(f"--resume: the run in {os.fspath(out_dir)!r} went unstable; it cannot go on")
        run = cls(
            # A file without saved solver options predates the frequency default: its run was conservative.
            model, state, options, out_dir, SolverOptions(**{"timestep": "conservative", **solver_options}),
            meta,
            checkpoint_seconds if checkpoint_seconds is not None else saved_seconds, frame_strain,
            prepared=specimen,
        )  # fmt: skip
        run.series, run.cracks, run.frames, run.x_start = series, cracks, frames, x_start
        if progress.pop("stop_frame", False):
            # The frame of the state the last process stopped at is not on the schedule (run()).
            for values in frames.values():
                values.pop()
        run.progress = progress
        run.progress["status"] = "running"
        run._counter_base = {
            k: v
            for k, v in progress.get("timing", {}).items()
            if not k.endswith("_seconds") and k not in ("pair_capacity", "escaped_particles")
        }
        run.gauge.load_state_dict(gauge)
        # The step rule goes on at the safety factor its recoveries left (bit-identical resume).
        run.solver.recovery.restore(progress.get("recoveries", []))
        return run


def read_results(out_dir) -> dict:
    """The records of ``DIR/results.h5`` as numpy arrays and dicts: series, cracks, frames (step,
    strain; displacements stay in the file, see :func:`read_frame`), options, meta, specimen, progress,
    x_start, the gauge's H0 [m], and model facts (particle phase, radius, count, bonds)."""
    path = Path(out_dir) / RESULTS_FILE
    with h5py.File(path, "r") as f:
        run = f["run"]
        model = f["checkpoint/model"]
        out = {
            "series": {name: f["series"][name][...] for name in f["series"]},
            "cracks": {name: f["cracks"][name][...] for name in f["cracks"]},
            "frames": {"step": f["frames/step"][...], "strain": f["frames/strain"][...]},
            "options": json.loads(run.attrs["options"]),
            "meta": json.loads(run.attrs["meta"]),
            "specimen": json.loads(run.attrs["specimen"]),
            "progress": json.loads(run.attrs["progress"]),
            "x_start": run["x_start"][...],
            "particle_phase": model["particle_phase"][...],
            "particle_radius": model["particle_radius"][...],
            "particle_count": int(model["particle_phase"].shape[0]),
            "bonds": int(f["checkpoint/model/bonds"].attrs["count"]) if "bonds" in model else 0,
            "dt": float(f["checkpoint/state/dt"][0]) if "dt" in f["checkpoint/state"] else math.nan,
            "device": str(f["checkpoint"].attrs["device"]),
            "warpdem_version": str(f["checkpoint"].attrs["warpdem_version"]),
            "h0": float(run["gauge/h0"][()]) if "gauge" in run and "h0" in run["gauge"] else math.nan,
        }
        if "peak_floor" not in out["progress"]:
            # Files written before the floor was kept in progress: the run's own rule, from its bond model.
            strength = 0.0
            if "bonds" in model:
                strength = float(model["bonds/bond_model"].attrs.get("tensile_strength", 0.0))
            out["progress"]["peak_floor"] = out["options"].get("peak_floor_fraction", 0.1) * strength
    return out


def read_frame(out_dir, index: int) -> np.ndarray:
    """Particle displacements (n, 3) [m] of frame ``index`` of ``DIR/results.h5``."""
    with h5py.File(Path(out_dir) / RESULTS_FILE, "r") as f:
        return f["frames/displacement"][index].astype(float)
