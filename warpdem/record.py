"""HDF5 checkpoints: save a Model and a State to one file, load them back, resume bit-identically.

Layout of a checkpoint file (all quantities in SI units, as in :mod:`warpdem.model`)::

    /checkpoint                      attrs: format_version, warpdem_version, warp_version, device,
                                            created (ISO 8601, UTC), step, time [s], extra attrs
        /model                       attrs: body_count, particle_count, wall_count, radius_max [m],
                                            device
            <warp array field>       dataset, attr ``warp_dtype`` (e.g. "vec3d"): every wp.array of Model
            <numpy field>            dataset: body_input_index, body_of_input, wall_point_initial, gravity
            /initial                 datasets: the Model.initial dict (body_q, body_rot, ...)
            /features                attrs: the Features flags
            materials                compound dataset, one row per Material (name, density [kg/m^3],
                                     youngs_modulus [Pa], poisson_ratio, friction)
        /state                       attrs: neighbour_list_valid
            <state array>            dataset, attr ``warp_dtype``: State.array_names and particle_x
        /solver_options              attrs: the SolverOptions fields (None stored as "none"); optional

**Bit-identical resume.** Everything that decides the future of a run lives in the State (including
the neighbour list, its build positions and the shear history) or in the Model, and all of it is
stored exactly (float64 as float64). Loading a checkpoint on the same device and advancing it with a
:class:`~warpdem.solver.Solver` made from the same options gives bit for bit the same result as the run
that wrote it, on CPU (tested). On CUDA the default solver sums contact forces with float atomics,
whose order may vary from run to run, so bit-identity there needs ``SolverOptions(deterministic=True)``
(fixed-order sums), even without a resume. Take checkpoints
at **block boundaries**:
between :meth:`Solver.advance` calls or from its ``callback`` (called after every block), ideally at a
step that is a multiple of ``steps_per_block``; the automatic timestep is re-estimated at those
multiples, so a resumed run re-estimates at the same steps as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import errno
import os
import shutil
import warnings
from collections.abc import Mapping

import h5py
import numpy as np
import warp as wp

from .kernels.features import Features
from .materials import Material
from .model import Model, State

#: Bumped when the layout changes incompatibly; load_checkpoint refuses newer files.
FORMAT_VERSION = 1

#: Warp dtypes a Model/State array may have, by the name stored in the ``warp_dtype`` attribute.
#: (A table rather than getattr(wp, name) so a corrupt or hostile file cannot name arbitrary objects.)
_WARP_DTYPES = {
    t.__name__: t
    for t in (
        wp.bool,
        wp.int8,
        wp.uint8,
        wp.int16,
        wp.uint16,
        wp.int32,
        wp.uint32,
        wp.int64,
        wp.uint64,
        wp.float16,
        wp.float32,
        wp.float64,
        wp.vec2f,
        wp.vec3f,
        wp.vec4f,
        wp.vec2d,
        wp.vec3d,
        wp.vec4d,
        wp.vec2i,
        wp.vec3i,
        wp.vec4i,
        wp.quatf,
        wp.quatd,
        wp.mat22f,
        wp.mat33f,
        wp.mat44f,
        wp.mat22d,
        wp.mat33d,
        wp.mat44d,
        wp.transformf,
        wp.transformd,
        wp.spatial_vectorf,
        wp.spatial_vectord,
    )
}

# Model fields that are not plain arrays or scalars; stored in their own way.
_SPECIAL_MODEL_FIELDS = ("device", "features", "materials", "initial", "bonds")
# Names the writer sets on /checkpoint; extra_attrs may not use them.
_RESERVED_ATTRS = ("format_version", "warpdem_version", "warp_version", "device", "created", "step", "time")


def _warpdem_version() -> str:
    try:
        import warpdem

        version = getattr(warpdem, "__version__", None)
        if version:
            return str(version)
    except ImportError:  # pragma: no cover - we are inside warpdem
        pass
    try:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("warpdem")
        except PackageNotFoundError:
            return "unknown"
    except ImportError:  # pragma: no cover
        return "unknown"


def _write_warp_array(group: h5py.Group, name: str, array: wp.array) -> None:
    dtype_name = getattr(array.dtype, "__name__", str(array.dtype))
    if _WARP_DTYPES.get(dtype_name) is not array.dtype:
        raise TypeError(
            f"checkpoint: array '{name}' has Warp dtype {dtype_name!r}, which checkpoints do not "
            f"support (known: {', '.join(sorted(_WARP_DTYPES))})"
        )
    ds = group.create_dataset(name, data=array.numpy())
    ds.attrs["warp_dtype"] = dtype_name


def _options_to_dict(options) -> dict:
    if dataclasses.is_dataclass(options) and not isinstance(options, type):
        return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}
    if isinstance(options, Mapping):
        return dict(options)
    raise TypeError(f"solver_options = {options!r} must be a SolverOptions (dataclass) or a mapping")


def _to_python(value):
    """h5py attribute value -> plain Python (so SolverOptions(**d) and Material(...) get float/int/bool)."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def save_checkpoint(
    path, model: Model, state: State, solver_options=None, extra_attrs=None, write_extra=None
) -> None:
    """Write ``model`` and ``state`` to the HDF5 file ``path`` (atomically: readers never see half a file).

    Take checkpoints at block boundaries (between ``Solver.advance`` calls, or from its ``callback``),
    best at a step that is a multiple of ``steps_per_block``; see the module docstring.

    Args:
        path: file to write; replaced if it exists. The file is built in memory, then written to
            ``path + ".tmp"`` in the same folder, which is renamed onto ``path`` only once complete and
            flushed to disk (:func:`write_file_atomically`); a failed write raises :class:`OutputError`
            and leaves ``path`` as it was.
        model, state: what to save (any device; arrays are copied to the host).
        solver_options: the run's :class:`~warpdem.solver.SolverOptions` (or a mapping of its fields),
            stored so the run can be resumed with the same solver; ``None`` values are stored as "none".
        extra_attrs: further attributes for ``/checkpoint`` (str, numbers, small arrays), e.g. the
            load step of an experiment; they must not reuse the writer's own names.
        write_extra: optional ``write_extra(h5py.File)`` that adds the caller's own groups (outside
            ``/checkpoint``) to the same file before it is renamed into place, so they are saved atomically
            with the state (the loading tests keep their measurement series there).
    """
    path = os.fspath(path)
    extra_attrs = dict(extra_attrs or {})
    clash = sorted(set(extra_attrs) & set(_RESERVED_ATTRS))
    if clash:
        raise ValueError(
            f"save_checkpoint({path!r}): extra_attrs {clash} clash with attributes the writer sets"
        )
    options = _options_to_dict(solver_options) if solver_options is not None else None
    # The file is built in memory (HDF5's core driver) and only then written out with plain os.write
    # calls: h5py writing straight to a full disk crashed the interpreter (segmentation fault, dozens
    # of "Exception ignored" tracebacks), while os.write raises a clean OSError (ENOSPC, EROFS, EFBIG).
    with h5py.File(os.path.basename(path), "w", driver="core", backing_store=False) as f:
        root = f.create_group("checkpoint")
        root.attrs["format_version"] = FORMAT_VERSION
        root.attrs["warpdem_version"] = _warpdem_version()
        root.attrs["warp_version"] = str(wp.config.version)
        root.attrs["device"] = str(model.device)
        root.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        root.attrs["step"] = state.step
        root.attrs["time"] = state.time
        for key, value in extra_attrs.items():
            root.attrs[key] = value
        _write_model(root.create_group("model"), model)
        _write_state(root.create_group("state"), state)
        if options is not None:
            group = root.create_group("solver_options")
            for key, value in options.items():
                group.attrs[key] = "none" if value is None else value
        if write_extra is not None:
            write_extra(f)
        f.flush()
        image = f.id.get_file_image()
    write_file_atomically(path, image)


class OutputError(OSError):
    """A file could not be written (disk full, read-only, no permission); the previous file is kept.

    ``str()`` is one line that names the file, the cause and what was kept."""

    def __str__(self) -> str:
        return str(self.strerror)


def _write_all(fd: int, data) -> None:
    """os.write until every byte is out (a module function so tests can inject faults)."""
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        view = view[written:]


def write_file_atomically(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: to ``path + ".tmp"``, fsync, rename onto ``path``.

    Checks the free space first (the size is known), so a full disk is refused before anything is
    touched. On any failure the ``.tmp`` is removed and ``path`` is left as it was (the last good file).

    Raises:
        OutputError: the write failed; the message names the file, the errno and whether an older
            complete ``path`` is kept.
    """
    path = os.fspath(path)
    tmp = path + ".tmp"
    folder = os.path.dirname(os.path.abspath(path))
    kept = "the previous complete file is kept" if os.path.exists(path) else "no earlier file exists"
    try:
        free = shutil.disk_usage(folder).free
        if free < len(data):
            raise OSError(errno.ENOSPC, f"{len(data) / 1e6:.1f} MB needed, {free / 1e6:.1f} MB free")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            _write_all(fd, data)
            # Make the bytes durable before the rename, so a crash leaves either the old file or the new one.
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            reason = exc.strerror or str(exc)
            name = errno.errorcode.get(exc.errno, "") if exc.errno else ""
            raise OutputError(
                exc.errno, f"cannot write {path!r}: {reason}{f' ({name})' if name else ''}; {kept}"
            ) from exc
        raise


def _write_model(group: h5py.Group, model: Model) -> None:
    group.attrs["device"] = str(model.device)
    features = group.create_group("features")
    for f in dataclasses.fields(model.features):
        features.attrs[f.name] = bool(getattr(model.features, f.name))
    initial = group.create_group("initial")
    for key, value in model.initial.items():
        initial.create_dataset(key, data=np.asarray(value))
    _write_materials(group, model.materials)
    if model.bonds is not None:
        _write_bonds(group.create_group("bonds"), model.bonds)
    for f in dataclasses.fields(Model):
        name = f.name
        if name in _SPECIAL_MODEL_FIELDS:
            continue
        value = getattr(model, name)
        if isinstance(value, wp.array):
            _write_warp_array(group, name, value)
        elif isinstance(value, np.ndarray):
            group.create_dataset(name, data=value)
        elif isinstance(value, (bool, int, float, str, np.generic)):
            group.attrs[name] = value
        else:
            raise TypeError(
                f"checkpoint: Model.{name} is a {type(value).__name__}, which save_checkpoint "
                f"does not know how to store"
            )


def _write_materials(group: h5py.Group, materials: list) -> None:
    # One column per Material field, so fields added later (bond parameters) are stored without changes here.
    columns = [f.name for f in dataclasses.fields(Material)]
    dtype = np.dtype([(c, h5py.string_dtype("utf-8") if c == "name" else np.float64) for c in columns])
    table = np.empty(len(materials), dtype=dtype)
    for k, m in enumerate(materials):
        table[k] = tuple(getattr(m, c) for c in columns)
    group.create_dataset("materials", data=table)


def _write_bonds(group: h5py.Group, bonds) -> None:
    """The bond list: its arrays, its count and seed, and the BondModel's fields as attrs."""
    group.attrs["count"] = bonds.count
    group.attrs["seed"] = bonds.seed
    model_attrs = group.create_group("bond_model").attrs
    for f in dataclasses.fields(bonds.bond_model):
        model_attrs[f.name] = getattr(bonds.bond_model, f.name)
    for f in dataclasses.fields(bonds):
        value = getattr(bonds, f.name)
        if isinstance(value, wp.array):
            _write_warp_array(group, f.name, value)


def _read_bonds(path: str, group: h5py.Group, device):
    from .bond_params import BondModel
    from .bonds import Bonds

    bond_model = BondModel(**{k: _to_python(v) for k, v in group["bond_model"].attrs.items()})
    # Only the Bonds fields: a file may also hold "area", "inertia" and "polar" columns, which are skipped
    # (A, I and J come from R: kernels.bonds.bond_section).
    fields = {f.name for f in dataclasses.fields(Bonds)}
    arrays = {
        name: _read_warp_array(path, group[name], device) for name in group if name in fields - {"bond_model"}
    }
    return Bonds(
        count=int(group.attrs["count"]), bond_model=bond_model, seed=int(group.attrs["seed"]), **arrays
    )


def _write_state(group: h5py.Group, state: State) -> None:
    group.attrs["neighbour_list_valid"] = bool(getattr(state, "neighbour_list_valid", False))
    for name in (*state.array_names, "particle_x"):
        _write_warp_array(group, name, getattr(state, name))


# -- loading ----------------------------------------------------------------------------------------------
def _resolve_device(recorded: str, device):
    if device is not None:
        return wp.get_device(device)
    try:
        return wp.get_device(recorded)
    except Exception:  # Warp raises RuntimeError/ValueError for a device this machine lacks
        warnings.warn(f"checkpoint device {recorded!r} is not available here; loading on 'cpu'", stacklevel=3)
        return wp.get_device("cpu")


def _read_warp_array(path: str, ds: h5py.Dataset, device) -> wp.array:
    dtype_name = _to_python(ds.attrs.get("warp_dtype", ""))
    dtype = _WARP_DTYPES.get(dtype_name)
    if dtype is None:
        raise ValueError(f"checkpoint {path!r}: dataset {ds.name} has unknown warp_dtype {dtype_name!r}")
    return wp.array(ds[()], dtype=dtype, device=device)


def load_checkpoint(path, device=None) -> tuple[Model, State, dict]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Args:
        path: the HDF5 file.
        device: where to put the arrays ("cpu", "cuda:0", ...); default: the device recorded in the file,
            or "cpu" (with a warning) if this machine does not have it.

    Returns:
        ``(model, state, solver_options)``: a new :class:`Model`, a :class:`State` of it with the saved
        arrays (and ``neighbour_list_valid``, so a solver does not rebuild the list and resumes exactly),
        and a dict of the saved solver options (empty if none were saved) for ``SolverOptions(**d)``.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: ``path`` is not an HDF5 file, has no ``/checkpoint`` group, or lacks a required item.
    """
    path = os.fspath(path)
    with _open_checkpoint(path) as root:
        version = int(root.attrs.get("format_version", 0))
        if version > FORMAT_VERSION:
            raise ValueError(
                f"checkpoint {path!r} has format version {version}; this warpdem reads up to "
                f"{FORMAT_VERSION} (upgrade warpdem)"
            )
        for key in ("model", "state"):
            if key not in root:
                raise ValueError(f"checkpoint {path!r} has no /checkpoint/{key} group")
        dev = _resolve_device(_to_python(root.attrs.get("device", "cpu")), device)
        model = _read_model(path, root["model"], dev)
        state = _read_state(path, root["state"], model)
        options = {}
        if "solver_options" in root:
            for key, value in root["solver_options"].attrs.items():
                value = _to_python(value)
                options[key] = None if value == "none" else value
    return model, state, options


def _read_model(path: str, group: h5py.Group, device) -> Model:
    def missing(what: str) -> ValueError:
        return ValueError(
            f"checkpoint {path!r}: /checkpoint/model has no {what} (written by another warpdem version?)"
        )

    if "features" not in group or "initial" not in group or "materials" not in group:
        raise missing("features, initial or materials")
    feature_names = {f.name for f in dataclasses.fields(Features)}
    features = Features(**{k: bool(v) for k, v in group["features"].attrs.items() if k in feature_names})
    initial = {key: ds[()] for key, ds in group["initial"].items()}
    material_fields = {f.name for f in dataclasses.fields(Material)}
    materials = []
    table = group["materials"][()]
    for row in table:
        values = {c: _to_python(row[c]) for c in table.dtype.names if c in material_fields}
        materials.append(Material(**values))

    kwargs = dict(device=device, features=features, initial=initial, materials=materials)
    kwargs["bonds"] = _read_bonds(path, group["bonds"], device) if "bonds" in group else None
    for f in dataclasses.fields(Model):
        name = f.name
        if name in kwargs:
            continue
        if name in group:
            ds = group[name]
            kwargs[name] = _read_warp_array(path, ds, device) if "warp_dtype" in ds.attrs else ds[()]
        elif name in group.attrs:
            kwargs[name] = _to_python(group.attrs[name])
        else:
            raise missing(f"field '{name}'")
    return Model(**kwargs)


def _read_state(path: str, group: h5py.Group, model: Model) -> State:
    names = (*State(model).array_names, "particle_x")
    absent = [n for n in names if n not in group]
    if absent:
        raise ValueError(f"checkpoint {path!r}: /checkpoint/state lacks {absent}")
    arrays = {name: group[name][()] for name in names}
    # State(model) alone has no arrays for load_arrays to take dtypes from, so start from a full State
    # with the saved pair capacity (load_arrays then replaces every array with the saved one).
    state = model.state(pair_capacity=int(arrays["pair_j"].shape[0]))
    state.load_arrays(arrays)
    state.neighbour_list_valid = bool(group.attrs.get("neighbour_list_valid", False))
    return state


def checkpoint_info(path) -> dict:
    """The ``/checkpoint`` attributes of ``path`` (versions, device, created, step, time [s], extra attrs)."""
    with _open_checkpoint(os.fspath(path)) as root:
        return {k: _to_python(v) for k, v in root.attrs.items()}


@contextlib.contextmanager
def _open_checkpoint(path: str):
    """The ``/checkpoint`` group of ``path``, open for reading, with errors that name the path."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"checkpoint {path!r} does not exist")
    if not h5py.is_hdf5(path):
        raise ValueError(f"checkpoint {path!r} is not an HDF5 file")
    with h5py.File(path, "r") as f:
        if "checkpoint" not in f:
            raise ValueError(f"{path!r} is an HDF5 file but not a warpdem checkpoint (no /checkpoint group)")
        yield f["checkpoint"]


__all__ = [
    "FORMAT_VERSION", "OutputError", "save_checkpoint", "load_checkpoint", "checkpoint_info",
    "write_file_atomically",
]  # fmt: skip
