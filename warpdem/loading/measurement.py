"""The measurement record as the host sees it: what one device read per measurement tells (the layout and
the kernels that fill it are in kernels/measure.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from warpdem.kernels import measure as slots

#: Contact rows read with the first copy beyond the last measurement's count: a few platen contacts may
#: appear between two measurements; more than that costs a second read.
ROW_MARGIN = 64


@dataclasses.dataclass(frozen=True)
class Reading:
    """One measurement's values (kernels/measure.py fills them on the device)."""

    step: int  # the clock's step
    time: float  # simulated time [s]
    dt: float  # the timestep [s]
    kinetic: float  # kinetic energy of the free bodies [J] (fixed-order sum)
    bond_counts: dict  # {"intact": n, "residual": n, "broken": n} (no bonds: zeros)
    force_magnitude: float  # sum of |net force| over the free bodies [N] (fixed-order sum)
    body_z: np.ndarray  # z [m] of the gauge bodies (the two platens, then their glued bodies)
    body_force_z: np.ndarray  # z of their net forces [N]
    contact_key: np.ndarray  # int64 keys i * particle_count + j of the platen contacts (device order)
    contact_z: np.ndarray  # z [m] of their contact points
    contact_end: np.ndarray  # int, 0 bottom platen, 1 top platen


class MeasurementRecord:
    """The device record of a gauge with ``gauge_bodies`` body rows, and its read.

    Args:
        device: the model's device.
        gauge_bodies: body rows (the platens and the bodies glued to them).
        particle_count: the model's particles (contact keys must stay exact in float64).
    """

    def __init__(self, device, gauge_bodies: int, particle_count: int):
        if particle_count**2 >= 2**53:
            raise ValueError(
                f"particle_count = {particle_count}: the measurement record keeps contact keys "
                f"(i * particle_count + j) in float64; allowed: at most {int(2**26.5)} particles"
            )
        self.device = wp.get_device(device)
        self.gauge_bodies = int(gauge_bodies)
        self.rows_start = slots.contact_rows_start(self.gauge_bodies)
        self.row_count = wp.zeros(1, dtype=wp.int32, device=self.device)
        self.array = wp.zeros(slots.record_size(self.gauge_bodies, 0), dtype=wp.float64, device=self.device)
        self._expected_rows = ROW_MARGIN
        self._host = None  # pinned host buffer (CUDA)

    @property
    def row_capacity(self) -> int:
        return (self.array.shape[0] - self.rows_start) // slots.CONTACT_ROW

    def fit(self, contact_rows: int) -> None:
        """Room for ``contact_rows`` contact rows (one per candidate pair and bond: it cannot overflow)."""
        if self.row_capacity != contact_rows:
            size = slots.record_size(self.gauge_bodies, contact_rows)
            self.array = wp.zeros(size, dtype=wp.float64, device=self.device)

    def read(self) -> Reading:
        """The record filled by the last launches, in one device read: the header, the body rows and as
        many contact rows as the last measurement had plus ROW_MARGIN; more rows take a second read."""
        guess = min(self._expected_rows, self.row_capacity)
        values = self._copy(0, self.rows_start + slots.CONTACT_ROW * guess)
        rows = min(int(values[slots.REC_ROW_COUNT]), self.row_capacity)
        if rows > guess:
            rest = self._copy(len(values), self.rows_start + slots.CONTACT_ROW * rows)
            values = np.concatenate([values, rest])
        self._expected_rows = rows + ROW_MARGIN
        body = values[slots.RECORD_HEADER : self.rows_start].reshape(-1, slots.BODY_ROW)
        contacts = values[self.rows_start : self.rows_start + slots.CONTACT_ROW * rows]
        contacts = contacts.reshape(-1, slots.CONTACT_ROW)
        return Reading(
            step=int(values[slots.REC_STEP]),
            time=float(values[slots.REC_TIME]),
            dt=float(values[slots.REC_DT]),
            kinetic=float(values[slots.REC_KINETIC]),
            bond_counts={
                "intact": int(values[slots.REC_BONDS_INTACT]),
                "residual": int(values[slots.REC_BONDS_RESIDUAL]),
                "broken": int(values[slots.REC_BONDS_BROKEN]),
            },
            force_magnitude=float(values[slots.REC_FORCE_MAGNITUDE]),
            body_z=body[:, 0].copy(),
            body_force_z=body[:, 1].copy(),
            contact_key=contacts[:, 0].astype(np.int64),
            contact_z=contacts[:, 1].copy(),
            contact_end=contacts[:, 2].astype(np.int64),
        )

    def _copy(self, start: int, stop: int) -> np.ndarray:
        """Slots [start, stop) of the record as a numpy copy: one device read. On a GPU through a pinned
        buffer (a pageable one is staged by the driver and allocated per call)."""
        if not self.device.is_cuda:
            return self.array[start:stop].numpy().copy()
        count = stop - start
        if self._host is None or self._host.shape[0] < count:
            size = 2 * max(count, self.rows_start)  # room for the rows to grow
            self._host = wp.empty(size, dtype=wp.float64, device="cpu", pinned=True)
        wp.copy(self._host, self.array, 0, start, count)
        wp.synchronize_device(self.device)
        return self._host.numpy()[:count].copy()
