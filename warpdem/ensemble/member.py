"""One ensemble member: run (or resume) it in a process of its own, and read what it left.

Every attempt at a member is a fresh Python process (:func:`launch_member` starts it; it runs
:func:`run_member`), in the member's folder:

* ``results.h5``, ``summary.json``, figures: what ``warpdem run`` writes (the run is resumable from
  ``results.h5``, rewritten atomically every ``checkpoint_minutes``);
* ``member.json``: the member's configuration, its status and one record per attempt (process id, the
  id of the process that launched it, host, start and end times, the step it resumed from);
* ``member.log``: the attempts' output.

Why a process per attempt: a crash or a kill of the simulation cannot take the ensemble (or a Dask worker)
with it, the run's Ctrl-C handling needs the main thread of its process (a Dask task runs in a worker
thread), and the process is limited to one thread.

Two processes never run one member at once: the attempt holds an exclusive ``flock`` on ``.lock`` in the
folder (released by the kernel when the process dies), and it stops when the process that launched it is
gone (a killed Dask worker's orphan would otherwise go on writing while the scheduler re-runs the member
elsewhere). An attempt that finds ``results.h5`` resumes from it; one that finds the member finished does
nothing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from .spec import _NOT_IDENTITY, EnsembleSpec, Member

RECORD_FILE = "member.json"
LOG_FILE = "member.log"
#: Member statuses that are final: the member is not run again (an unstable run stays unstable, and a
#: run that failed the quasi-static guard would fail it again).
FINAL = ("finished", "unstable", "not quasi-static")
#: Exit codes of a member process (as ``warpdem run``'s: 130 interrupted, 2 unstable, 3 not quasi-static).
EXIT_CODES = {"finished": 0, "unstable": 2, "not quasi-static": 3, "interrupted": 130}


#: The member process's program: a Ctrl-C while it still imports exits with 130 (interrupted) too.
_MEMBER_ENTRY = (
    "try:\n"
    "    from warpdem.ensemble.member import _member_process\n"
    "    _member_process()\n"
    "except KeyboardInterrupt:\n"
    "    raise SystemExit(130) from None\n"
)
#: Member processes this process has started and not yet seen end (interrupt_members signals them).
_LIVE: set = set()
_LIVE_LOCK = threading.Lock()
#: Set by interrupt_members: a member process that starts after it is signalled at once.
_STOPPING = threading.Event()


class MemberError(RuntimeError):
    """A member's process failed (exception, crash or killed): raised so a scheduler may retry it."""


@dataclass
class MemberResult:
    """What one member left: status, summary.json's contents and its attempts (see the module docstring)."""

    seed: int
    params: dict
    folder: Path
    status: str
    stop_reason: str = ""
    summary: dict | None = None
    attempts: list = field(default_factory=list)
    error: str = ""

    @property
    def name(self) -> str:
        return str(self.folder.name if not self.params else Path(self.folder.parent.name) / self.folder.name)


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def read_record(folder: Path) -> dict:
    path = Path(folder) / RECORD_FILE
    if not path.exists():
        return {}
    return json.loads(path.read_text())


def _write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False))
    os.replace(tmp, path)


def _identity(config: dict) -> dict:
    return {k: v for k, v in config.items() if k not in _NOT_IDENTITY}


def check_config(folder: Path, record: dict, member: Member) -> None:
    """A folder holds one member's run: refuse to resume it as another (a calibration file's values
    count, where the record has them: records written before they did are resumed on the path)."""
    mine = _identity(member.config)
    if record and "calibration_values" not in record.get("config", {}):
        mine.pop("calibration_values", None)
    theirs = _identity(record.get("config", {})) if record else mine
    if theirs != mine:
        differ = [f"{k} {theirs.get(k)!r} (the folder's) against {mine.get(k)!r}"
                  for k in sorted(set(theirs) | set(mine)) if theirs.get(k) != mine.get(k)]  # fmt: skip
        raise MemberError(
            f"{folder} holds a run of another configuration: {'; '.join(differ)}; give the ensemble "
            "another folder (or remove this one)"
        )


@contextlib.contextmanager
def member_lock(folder: Path):
    """An exclusive lock on ``folder/.lock`` for the attempt (waits for one still running). Filesystems
    without ``flock`` (some network mounts) go without it, with a warning."""
    import fcntl

    handle = open(Path(folder) / ".lock", "a+")  # noqa: SIM115 - held for the whole attempt
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX)
        except OSError as exc:
            print(f"warpdem ensemble: no lock on {folder} ({exc}); make sure no other process runs it")
        yield
    finally:
        handle.close()


def result_of(member: Member, root: Path, error: str = "") -> MemberResult:
    """Read a member's folder: member.json and (where written) summary.json."""
    folder = Path(root) / member.folder
    record = read_record(folder)
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
    return MemberResult(
        seed=member.seed,
        params=dict(member.params),
        folder=folder,
        status=record.get("status", "not started"),
        stop_reason=record.get("stop_reason", ""),
        summary=summary,
        attempts=record.get("attempts", []),
        error=error,
    )


# -- in the member's process ---------------------------------------------------------------------------------
def run_member(spec: EnsembleSpec, member: Member, root) -> str:
    """Run or resume ``member`` in this process (the main thread: the run defers Ctrl-C to a measurement);
    return its status. Called by :func:`_member_process`; usable directly for debugging."""
    folder = Path(root) / member.folder
    folder.mkdir(parents=True, exist_ok=True)
    with member_lock(folder):
        record = read_record(folder)
        check_config(folder, record, member)
        if record.get("status") in FINAL:
            return record["status"]
        attempt = {
            "pid": os.getpid(),
            "launcher_pid": os.getppid(),
            "host": socket.gethostname(),
            "started": _now(),
            "resumed_from_step": None,
        }
        record.update(config=member.config, status="running", stop_reason="")
        record.setdefault("attempts", []).append(attempt)
        record_path = folder / RECORD_FILE
        _write_json_atomic(record_path, record)
        try:
            status, reason = _run(spec, member, folder, attempt, record, record_path)
        except KeyboardInterrupt:  # Ctrl-C before the run's own handler took over (the specimen build)
            attempt.update(ended=_now(), status="interrupted")
            record.update(status="interrupted", stop_reason="interrupted before the loading started")
            _write_json_atomic(record_path, record)
            return "interrupted"
        except BaseException as exc:
            attempt.update(ended=_now(), status="failed", error=f"{type(exc).__name__}: {exc}")
            record.update(status="failed", stop_reason=attempt["error"])
            _write_json_atomic(record_path, record)
            raise
        attempt.update(ended=_now(), status=status)
        record.update(status=status, stop_reason=reason)
        _write_json_atomic(record_path, record)
        return status


def _run(spec: EnsembleSpec, member: Member, folder: Path, attempt: dict, record, record_path):
    import warp as wp

    from ..loading import LoadingRun
    from ..loading.report import write_report
    from ..loading.run import RESULTS_FILE

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING  # Warp 1.x logs its banner and module loads at INFO
    wp.init()
    device = spec.device
    if device == "auto":
        device = "cuda" if wp.is_cuda_available() else "cpu"
    d = wp.get_device(device)
    attempt["device"] = d.name if d.is_cuda else f"cpu ({d.name})"
    checkpoint_seconds = 60.0 * spec.checkpoint_minutes
    if (folder / RESULTS_FILE).exists():
        try:
            run = LoadingRun.resume(folder, device=device, checkpoint_seconds=checkpoint_seconds)
        except RuntimeError as exc:  # an unstable run cannot go on: it is this member's result
            write_report(folder, usd=spec.usd, quiet=True)
            return "unstable", str(exc)
        attempt["resumed_from_step"] = int(run.state.step)
    elif spec.mortar:
        from ..loading.mortar import prepare_mortar_run

        specimen, loading, _ = spec.split(member.params)  # fresh dicts: popped from below
        own = {k: specimen.pop(k) for k in ("scale", "calibration") if k in specimen}
        run = prepare_mortar_run(
            spec.test, spec.preset, folder, seed=member.seed, device=device,
            rate_factor=loading.pop("rate_factor", 1.0), specimen=specimen, **own, **loading,
            solver_options=spec.solver_options(member.params), checkpoint_seconds=checkpoint_seconds,
            meta={"device_name": attempt["device"], "ensemble_member": member.config},
        )  # fmt: skip
    else:
        run = _concrete_run(spec, member, folder, device, attempt["device"], checkpoint_seconds)
    progress = run.run(progress=False)
    write_report(folder, usd=spec.usd, quiet=True)
    return progress["status"], progress["stop_reason"]


def _concrete_run(
    spec: EnsembleSpec, member: Member, folder: Path, device: str, device_name: str, checkpoint_seconds: float
):
    """A concrete member's specimen (build_specimen) and its LoadingRun, with `warpdem run`'s meta."""
    from ..loading import LoadingOptions, LoadingRun
    from ..specimen.build import build_specimen

    specimen, loading, _ = spec.split(member.params)
    result = build_specimen(
        spec.preset,
        seed=member.seed,
        device=device,
        progress=False,
        deterministic=spec.deterministic,
        **specimen,
    )
    options = LoadingOptions(test=spec.test, **loading)
    preset = spec.preset if isinstance(spec.preset, str) else "custom"
    group = spec.preset if isinstance(spec.preset, str) else specimen.get("group")
    # The keys `warpdem run` keeps (cli.cmd_run), so that `warpdem report` treats both alike.
    meta = {
        "device_name": device_name,
        "scale": specimen.get("scale", 1.0),
        "seed": member.seed,
        "fast": spec.fast,
        "preset": preset,
        "group": group,
        "specimen_summary": result.summary,
        "platen_speed": options.speed,
        "ensemble_member": member.config,
    }
    return LoadingRun(
        result.model,
        result.state,
        options,
        folder,
        spec.solver_options(member.params),
        meta,
        checkpoint_seconds=checkpoint_seconds,
    )


def _watch_launcher(launcher_pid: int) -> None:
    """Stop this process once the process that launched it is gone (reparented): on Linux at once
    (PR_SET_PDEATHSIG), elsewhere within a second (a polling thread)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != launcher_pid:  # gone before the signal was set up
        os._exit(137)

    def poll():
        while True:
            time.sleep(1.0)
            if os.getppid() != launcher_pid:
                os._exit(137)

    threading.Thread(target=poll, daemon=True, name="warpdem-launcher-watch").start()


def _member_process() -> None:
    """Entry point of a member process: (spec, member, root, launcher pid) arrive pickled on stdin."""
    spec, member, root, launcher_pid = pickle.load(sys.stdin.buffer)
    _watch_launcher(launcher_pid)
    status = run_member(spec, member, root)
    sys.exit(EXIT_CODES.get(status, 1))


# -- in the launching process --------------------------------------------------------------------------------
def _child_env() -> dict:
    """The member's environment: one thread for the numeric libraries, and this process's warpdem
    first on the path (a source checkout run with PYTHONPATH, say) unless it is an installed package."""
    env = dict(os.environ)
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
        env[name] = "1"
    root = Path(__file__).resolve().parents[2]
    if not {"site-packages", "dist-packages"} & set(root.parts):
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(root), env.get("PYTHONPATH", "")) if p)
    return env


def launch_member(spec: EnsembleSpec, member: Member, root) -> MemberResult:
    """Run one member to its end in a new process (or return at once if it is finished); return what it
    left. Raises :class:`MemberError` if the process failed, crashed or was killed (not on Ctrl-C: an
    interrupted member comes back with status ``interrupted``)."""
    root = Path(root).resolve()  # the member process gets it as text, and must not depend on a cwd
    folder = root / member.folder
    record = read_record(folder)
    check_config(folder, record, member)
    if record.get("status") in FINAL:
        return result_of(member, root)
    folder.mkdir(parents=True, exist_ok=True)
    # A Ctrl-C that comes while the member process is still importing is an interruption too (exit 130).
    code = [sys.executable, "-c", _MEMBER_ENTRY]
    payload = pickle.dumps((spec, member, str(root), os.getpid()))
    with open(folder / LOG_FILE, "ab") as log:
        log.write(f"--- attempt from pid {os.getpid()} on {socket.gethostname()} at {_now()}\n".encode())
        log.flush()
        # A process group of its own (setsid): a Ctrl-C (or a signal to the launcher's process group)
        # reaches the member once, forwarded by interrupt_members(), whether or not it reached the group; a
        # second SIGINT would abort the run without saving its results.h5.
        proc = subprocess.Popen(
            code,
            stdin=subprocess.PIPE,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=_child_env(),
            start_new_session=True,
        )
        with _LIVE_LOCK:
            _LIVE.add(proc)
            if _STOPPING.is_set():  # started while the others were being stopped
                proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(payload)
        finally:
            with _LIVE_LOCK:
                _LIVE.discard(proc)
    if proc.returncode not in EXIT_CODES.values():
        tail = (folder / LOG_FILE).read_text(errors="replace").strip().splitlines()[-5:]
        raise MemberError(
            f"{member.folder}: the member process exited with {proc.returncode}: " + " | ".join(tail)
        )
    result = result_of(member, root)
    if proc.returncode == EXIT_CODES["interrupted"] and result.status not in FINAL + ("interrupted",):
        result = dataclasses.replace(result, status="interrupted")  # stopped before it wrote a record
    return result


def interrupt_members() -> int:
    """Send one SIGINT to every member process this process is running, and to any it starts until
    :func:`clear_interrupt` (each saves its results.h5 at its next measurement and stops); returns how
    many were running."""
    with _LIVE_LOCK:
        _STOPPING.set()
        live = [p for p in _LIVE if p.poll() is None]
        for proc in live:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGINT)
    return len(live)


def clear_interrupt() -> None:
    """Members may start again (a new ensemble in this process after an interrupted one)."""
    _STOPPING.clear()
