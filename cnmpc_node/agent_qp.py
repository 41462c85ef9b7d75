"""One agent's corridor QP with its repairs in one compiled call (``agentqp.c``).

:meth:`cnmpc_node.sqp.CorridorSqp._agent_qp` solves an agent's QP, adds back the rows its
answer violates and solves again, DAQP starting from the working set of the solve before.
In Python each DAQP call costs about 40 us besides DAQP itself (the buffers, the row checks,
the package's wrapper), as much as a third of DAQP's own time on these QPs; ``agentqp.c``
runs the same loop on the same rows in C and calls DAQP's C API (``daqp_quadprog``, which the
``daqp`` package's extension exports) directly. It is built with the other kernels by ``make
build-native`` (:mod:`cnmpc_node.native`) and used only with the ``daqp`` package at the
version whose structs it was written for (:data:`DAQP_VERSION`); otherwise, or without the
library, the Python loop runs, with the same answers to rounding.
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from dataclasses import dataclass

import numpy as np

from cnmpc_node import condensed, native
from cnmpc_node.model import NX, FloatArray


@dataclass(frozen=True)
class AgentQpBatch:
    """The QPs of the agents solved in one iteration, one entry per agent along axis 0."""

    H: FloatArray
    g: FloatArray
    A: FloatArray
    soft: FloatArray
    lba: FloatArray
    real: np.ndarray
    active: np.ndarray
    lbx: FloatArray
    ubx: FloatArray
    positions: FloatArray | None = None
    """With ``normals``: the agents' position sensitivities (agents, N, 3, n)."""
    normals: FloatArray | None = None
    """Lazy rows (:meth:`cnmpc_node.assembly.QpAssembly.rows` with ``lazy``): each corridor
    row's normal (agents, rows, 3); ``A`` then holds only the terminal rows, and only the
    compiled loop can solve the batch."""


_BATCH_DTYPES = (float, float, float, float, float, bool, bool, float, float)
"""The C types :func:`agentqp.c` reads the arrays of an :class:`AgentQpBatch` as, in order."""

DAQP_VERSION = "0.11.0"
"""The daqp release whose ``DAQPProblem`` and ``DAQPResult`` ``agentqp.c`` repeats."""


def _quadprog_address() -> int | None:
    """Return the address of the installed daqp's ``daqp_quadprog``, or None when the QPs
    do not go to the daqp package or it is another version."""
    package = condensed.daqp_package()
    if package is None:
        return None
    try:
        if importlib.metadata.version("daqp") != DAQP_VERSION:
            return None
        extension = ctypes.CDLL(package.__file__)
        return ctypes.cast(extension.daqp_quadprog, ctypes.c_void_p).value
    except (OSError, AttributeError, importlib.metadata.PackageNotFoundError):
        return None


class CompiledAgentQp:
    """The compiled loop for QPs of ``n`` inputs and up to ``rows`` rows, with its buffers."""

    def __init__(self, library: ctypes.CDLL, quadprog: int, n: int, rows: int) -> None:
        self.n, self.rows = n, rows
        self._kernel = library.cnmpc_agent_qp
        self._kernel.restype = ctypes.c_int
        self._kernel.argtypes = (
            [ctypes.c_void_p]
            + [ctypes.c_int] * 3
            + [ctypes.c_void_p] * 9
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p] * 12
        )
        self._quadprog = quadprog
        size = n + 1
        self._h = np.zeros((size, size))
        self._f = np.zeros(size)
        self._a = np.zeros((rows, size))
        self._upper = np.zeros(size + rows)
        self._lower = np.zeros(size + rows)
        self._sense = np.zeros(size + rows, dtype=np.intc)
        self._x = np.zeros(size)
        self._lam = np.zeros(size + rows)
        self._inside = np.zeros(rows, dtype=np.uint8)
        self._du = np.zeros(n)
        self._counts = np.zeros(2, dtype=np.intc)
        self._work = [
            array.ctypes.data
            for array in (self._h, self._f, self._a, self._upper, self._lower, self._sense)
        ] + [array.ctypes.data for array in (self._x, self._lam, self._inside, self._du)]
        self._calls = self._counts.ctypes.data
        self._iterations = self._calls + self._counts.itemsize
        self._batch: AgentQpBatch | None = None
        self._sources: list[np.ndarray | None] = []
        self._kept: list[np.ndarray | None] = []
        self._addresses: list[tuple[int, int]] = []
        self._rows_now = 0
        self._lazy = library.cnmpc_agent_qp_lazy
        self._lazy.restype = ctypes.c_int
        self._lazy.argtypes = self._kernel.argtypes + [ctypes.c_int] * 2 + [ctypes.c_void_p] * 3
        self._position_change = np.zeros(n)
        """Work of the lazy loop: the agent's position change at every stage (N x 3)."""
        self._position_change_at = self._position_change.ctypes.data
        self._slack_cost: tuple[float, float] | None = None
        self._max_repairs = 0
        self._args: list[float] = []
        self._per_agent: list[tuple[int, int, int]] = []
        self._call = self._kernel
        self._lazy_kept: list[np.ndarray] = []
        self._lazy_addresses: list[tuple[int, int]] = []
        self._stages = self._row_pairs = 0

    @property
    def calls(self) -> int:
        """DAQP calls made by this loop so far."""
        return int(self._counts[0])

    @property
    def iterations(self) -> int:
        """DAQP iterations of those calls."""
        return int(self._counts[1])

    def solve(
        self,
        batch: AgentQpBatch,
        j: int,
        slack_cost: tuple[float, float],
        max_repairs: int,
    ) -> FloatArray | None:
        """Solve agent ``j``'s QP of ``batch`` as :meth:`cnmpc_node.sqp.CorridorSqp._agent_qp`
        does in Python; None if DAQP failed. The batch's addresses are taken once, at its
        first agent, so an agent costs the call and nothing else."""
        if batch is not self._batch or slack_cost is not self._slack_cost:
            self._bind(batch)
            self._arguments(slack_cost, max_repairs)
        elif max_repairs != self._max_repairs:
            self._arguments(slack_cost, max_repairs)
        args = self._args
        for at, base, stride in self._per_agent:
            args[at] = base + j * stride
        solved = self._call(*args)
        return self._du.copy() if solved else None

    def _arguments(self, slack_cost: tuple[float, float], max_repairs: int) -> None:
        """Lay out the loop's arguments for the bound batch: everything but the addresses of
        agent ``j``'s entries (at ``self._per_agent``: position, base, stride) is the same
        for every agent of the batch."""
        self._slack_cost, self._max_repairs = slack_cost, max_repairs
        head: list[float] = [self._quadprog, self.n, self._rows_now, max_repairs]
        per_agent = [(len(head) + k, *address) for k, address in enumerate(self._addresses)]
        args = head + [0] * len(self._addresses) + [slack_cost[0], slack_cost[1]]
        args += [*self._work, self._calls, self._iterations]
        self._call = self._kernel
        if self._lazy_addresses:
            args += [self._stages, self._row_pairs]
            per_agent += [(len(args) + k, *at) for k, at in enumerate(self._lazy_addresses)]
            args += [0] * len(self._lazy_addresses) + [self._position_change_at]
            self._call = self._lazy
        self._args, self._per_agent = args, per_agent

    def _bind(self, batch: AgentQpBatch) -> None:
        agents, rows, n = batch.A.shape
        if rows > self.rows or n != self.n:
            raise ValueError(f"QPs of {rows} x {n} do not fit this loop's {self.rows} x {self.n}")
        arrays: tuple[np.ndarray, ...] = (batch.H, batch.g, batch.A, batch.soft, batch.lba)
        arrays += (batch.real, batch.active, batch.lbx, batch.ubx)
        if any(a.shape[0] != agents for a in arrays):
            raise ValueError("the batch's arrays must have one entry per agent")
        # An array passed as it is (no copy) that the batch before had in the same place has
        # the same address: the QP and row buffers come back every iteration.
        if len(self._sources) != len(arrays):
            self._sources = [None] * len(arrays)
            self._kept = [None] * len(arrays)
            self._addresses = [(0, 0)] * len(arrays)
        for slot, (array, dtype) in enumerate(zip(arrays, _BATCH_DTYPES, strict=True)):
            if array is self._sources[slot]:
                continue
            kept = np.ascontiguousarray(array, dtype=dtype)
            self._sources[slot] = array if kept is array else None
            self._kept[slot] = kept
            self._addresses[slot] = (kept.ctypes.data, kept.strides[0])
        self._lazy_addresses = []
        if batch.normals is not None:
            if batch.positions is None:
                raise ValueError("lazy rows need the agents' position sensitivities")
            lazy = [np.ascontiguousarray(a, dtype=float) for a in (batch.positions, batch.normals)]
            stages = lazy[0].shape[1]
            corridor = rows - 2 * (NX - 3)  # the terminal rows' speeds and attitude, both sides
            if (
                lazy[0].shape != (agents, stages, 3, n)
                or lazy[1].shape != (agents, rows, 3)
                or corridor % stages
            ):
                raise ValueError("the lazy rows' normals or sensitivities do not fit the QPs")
            self._lazy_kept = lazy
            self._lazy_addresses = [(a.ctypes.data, a.strides[0]) for a in lazy]
            self._stages, self._row_pairs = stages, corridor // stages
        self._rows_now = rows
        self._batch = batch


def compiled_agent_qp(n: int, rows: int) -> CompiledAgentQp | None:
    """Return the compiled loop, or None without its library or without the daqp package at
    0.11 (the caller runs the Python loop; the kernel is then not loaded, and the controller's
    start-up line lists it only when it runs)."""
    quadprog = _quadprog_address()
    if quadprog is None:  # not loaded at all, so the start-up line does not list it
        return None
    library = native.load_kernel("agentqp")
    if library is None:
        return None
    return CompiledAgentQp(library, quadprog, n, rows)
