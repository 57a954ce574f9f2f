"""Crack events: the growable device buffer the bond kernel writes into, and its host-side record.

Each bond failure is one event (kernels/bonds.py, ``CrackEvents``). The solver empties the device
buffer at the start of every block and drains it to the host after the block, so the buffer only
needs room for one block's failures; if it overflows, the solver grows it and redoes the block.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from warpdem.kernels.bonds import CrackEvents

#: Fields of a crack event and their Warp types (units: time s, position m, stresses Pa).
EVENT_FIELDS = {
    "bond": wp.int32,
    "step": wp.int64,
    "time": wp.float64,
    "position": wp.vec3d,
    "normal": wp.vec3d,
    "mode": wp.int32,
    "contact_class": wp.int32,
    "sigma_max": wp.float64,
    "sigma_min": wp.float64,
    "tau_max": wp.float64,
    "tensile": wp.float64,
    "compressive": wp.float64,
    "shear_strength": wp.float64,
}


class CrackEventBuffer:
    """Device buffer of one block's crack events plus the host list of all drained events."""

    def __init__(self, device, capacity: int):
        self.device = wp.get_device(device)
        self.struct = self._allocate(capacity)
        self._chunks: list[dict] = []
        self._host: dict | None = None  # pinned host mirrors of the fields (CUDA), capacity-sized

    def _allocate(self, capacity: int) -> CrackEvents:
        e = CrackEvents()
        e.count = wp.zeros(1, dtype=wp.int32, device=self.device)
        e.overflow = wp.zeros(1, dtype=wp.int32, device=self.device)
        for name, dtype in EVENT_FIELDS.items():
            setattr(e, name, wp.zeros(capacity, dtype=dtype, device=self.device))
        return e

    @property
    def capacity(self) -> int:
        return self.struct.bond.shape[0]

    def reset(self) -> None:
        """Empty the device buffer (start of a block)."""
        self.struct.count.zero_()
        self.struct.overflow.zero_()

    def grow(self, needed: int) -> None:
        """Reallocate a buffer for at least ``needed`` events: the block overflowed it (it must be redone,
        and graphs that captured the old buffer re-captured). ``needed``: the block's event count."""
        self.struct = self._allocate(max(2 * self.capacity, int(1.5 * needed) + 256))

    def drain(self, count: int) -> None:
        """Move the block's ``count`` events (the device counter, from the block report) to the host list
        (only the rows written: the buffer is sized for the worst block, thousands of rows, and is copied
        field by field), sorted by step and then bond index. The kernels append in whatever order the
        threads reach the atomic counter, which on a GPU varies from run to run; sorted, the list is the
        same on every run (deterministic mode, resume)."""
        if count:
            count = min(count, self.capacity)
            chunk = self._copy_to_host(count)
            order = np.lexsort((chunk["bond"], chunk["step"]))
            self._chunks.append({name: values[order] for name, values in chunk.items()})

    def adopt_history(self, other: CrackEventBuffer) -> None:
        """Take over the drained events of ``other`` (the buffer of the parts this one replaces)."""
        self._chunks = other._chunks

    def chunk_count(self) -> int:
        """Blocks of events drained so far (a mark for :meth:`discard_after`)."""
        return len(self._chunks)

    def discard_after(self, chunks: int) -> None:
        """Forget the events drained after the mark ``chunks`` (a block that is redone)."""
        del self._chunks[chunks:]

    def _copy_to_host(self, count: int) -> dict:
        """The first ``count`` rows of every field as numpy arrays. On a GPU the 13 copies are queued
        into pinned host buffers and waited for once: a block after the peak has failures in nearly
        every block, and 13 synchronous copies cost more than the block's own host checks."""
        if not self.device.is_cuda:
            return {name: getattr(self.struct, name)[:count].numpy() for name in EVENT_FIELDS}
        if self._host is None or self._host["bond"].shape[0] != self.capacity:
            self._host = {
                name: wp.empty(self.capacity, dtype=dtype, device="cpu", pinned=True)
                for name, dtype in EVENT_FIELDS.items()
            }
        for name in EVENT_FIELDS:
            wp.copy(self._host[name], getattr(self.struct, name), count=count)
        wp.synchronize_device(self.device)
        return {name: self._host[name].numpy()[:count].copy() for name in EVENT_FIELDS}

    def events(self, clear: bool = False) -> dict:
        """All drained events as numpy arrays by field (one row per failure, by step, then bond index);
        ``clear`` empties the host list afterwards."""
        out = {}
        for name, dtype in EVENT_FIELDS.items():
            parts = [c[name] for c in self._chunks]
            if parts:
                out[name] = np.concatenate(parts)
            elif dtype is wp.vec3d:
                out[name] = np.zeros((0, 3))
            else:
                out[name] = np.zeros(0, dtype=wp.dtype_to_numpy(dtype))
        if clear:
            self._chunks = []
        return out
