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

A repair only appends rows (H, g and the bounds stay), so the compiled loop keeps DAQP's
workspace across an agent QP's rounds (:attr:`CompiledAgentQp.keep_work`): the factor of H,
the rows of ``M = A R^-1`` already formed and the working set's factors stay, and a repair
forms only its new rows. A fresh ``daqp_quadprog`` per round redid all of it: its setup
(about 36 us, plus 0.32 us a row and 0.16 us a constraint of the working set passed in) was
two thirds of a repair's DAQP time on the 7-agent files' slowest solves. The answers agree
with fresh solves to DAQP's tolerance (the new rows round differently, and the working set's
factors were built in another order).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from dataclasses import dataclass

import numpy as np

from cnmpc_node import condensed, native
from cnmpc_node.kernel_calls import KernelArguments, kernel_function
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


DAQP_FUNCTIONS = (
    "daqp_quadprog",
    "setup_daqp_main",
    "daqp_solve",
    "daqp_update_d",
    "free_daqp_workspace",
    "free_daqp_ldp",
)
"""The functions of DAQP's C API that ``agentqp.c`` calls, in the order it takes them."""


def _daqp_addresses() -> list[int] | None:
    """Return the addresses of :data:`DAQP_FUNCTIONS` in the installed daqp, or None when
    the QPs do not go to the daqp package or it is another version."""
    package = condensed.daqp_package()
    if package is None:
        return None
    try:
        if importlib.metadata.version("daqp") != DAQP_VERSION:
            return None
        extension = ctypes.CDLL(package.__file__)
        addresses = [
            ctypes.cast(getattr(extension, name), ctypes.c_void_p).value for name in DAQP_FUNCTIONS
        ]
    except (OSError, AttributeError, importlib.metadata.PackageNotFoundError):
        return None
    found = [address for address in addresses if address is not None]
    return found if len(found) == len(DAQP_FUNCTIONS) else None


class CompiledAgentQp:
    """The compiled loop for QPs of ``n`` inputs and up to ``rows`` rows, with its buffers.

    ``daqp``: the addresses of :data:`DAQP_FUNCTIONS`."""

    keep_work = True
    """Keep DAQP's workspace across an agent QP's repairs (False: a fresh ``daqp_quadprog``
    per round, as before; the same QPs)."""

    def __init__(self, library: ctypes.CDLL, daqp: list[int], n: int, rows: int) -> None:
        self.n, self.rows = n, rows
        argtypes = (
            [ctypes.c_void_p] * 2
            + [ctypes.c_int] * 3
            + [ctypes.c_void_p] * 9
            + [ctypes.c_double] * 2
            + [ctypes.c_void_p] * 13
        )
        self._kernel = kernel_function(library, "cnmpc_agent_qp", ctypes.c_int, argtypes)
        lazy_argtypes = argtypes + [ctypes.c_int] * 2 + [ctypes.c_void_p] * 3
        self._lazy = kernel_function(library, "cnmpc_agent_qp_lazy", ctypes.c_int, lazy_argtypes)
        self._quadprog = daqp[0]
        self._daqp_kept = (ctypes.c_void_p * 5)(*daqp[1:])
        self._kept_address = ctypes.addressof(self._daqp_kept)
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
        self._counts = np.zeros(3, dtype=np.intc)
        self._work = [
            array.ctypes.data
            for array in (self._h, self._f, self._a, self._upper, self._lower, self._sense)
        ] + [array.ctypes.data for array in (self._x, self._lam, self._inside, self._du)]
        self._calls = self._counts.ctypes.data
        self._iterations = self._calls + self._counts.itemsize
        self._kept_rounds = self._calls + 2 * self._counts.itemsize
        self._batch: AgentQpBatch | None = None
        self._batch_arguments = KernelArguments(*_BATCH_DTYPES)
        self._lazy_arguments = KernelArguments(float, float)
        self._addresses: list[tuple[int, int]] = []
        self._rows_now = 0
        self._position_change = np.zeros(n)
        """Work of the lazy loop: the agent's position change at every stage (N x 3)."""
        self._position_change_at = self._position_change.ctypes.data
        self._slack_cost: tuple[float, float] | None = None
        self._max_repairs = 0
        self._args: list[float | None] = []
        self._per_agent: list[tuple[int, int, int]] = []
        self._call = self._kernel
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

    @property
    def kept_rounds(self) -> int:
        """Repairs of those calls that DAQP solved in the workspace it kept."""
        return int(self._counts[2])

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
        args[1] = self._kept_address if self.keep_work else None
        for at, base, stride in self._per_agent:
            args[at] = base + j * stride
        solved = self._call(*args)
        return self._du.copy() if solved else None

    def _arguments(self, slack_cost: tuple[float, float], max_repairs: int) -> None:
        """Lay out the loop's arguments for the bound batch: everything but the addresses of
        agent ``j``'s entries (at ``self._per_agent``: position, base, stride) is the same
        for every agent of the batch."""
        self._slack_cost, self._max_repairs = slack_cost, max_repairs
        head: list[float | None] = [self._quadprog, None, self.n, self._rows_now, max_repairs]
        per_agent = [(len(head) + k, *address) for k, address in enumerate(self._addresses)]
        args = head + [0] * len(self._addresses) + [slack_cost[0], slack_cost[1]]
        args += [*self._work, self._calls, self._iterations, self._kept_rounds]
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
        # The QP and row buffers come back every iteration: the same arrays keep their
        # addresses (KernelArguments).
        at = self._batch_arguments(*arrays)
        self._addresses = list(zip(at, self._batch_arguments.strides, strict=True))
        self._lazy_addresses = []
        if batch.normals is not None:
            if batch.positions is None:
                raise ValueError("lazy rows need the agents' position sensitivities")
            positions, normals = batch.positions, batch.normals
            stages = positions.shape[1]
            corridor = rows - 2 * (NX - 3)  # the terminal rows' speeds and attitude, both sides
            if (
                positions.shape != (agents, stages, 3, n)
                or normals.shape != (agents, rows, 3)
                or corridor % stages
            ):
                raise ValueError("the lazy rows' normals or sensitivities do not fit the QPs")
            lazy_at = self._lazy_arguments(positions, normals)
            self._lazy_addresses = list(zip(lazy_at, self._lazy_arguments.strides, strict=True))
            self._stages, self._row_pairs = stages, corridor // stages
        self._rows_now = rows
        self._batch = batch


def compiled_agent_qp(n: int, rows: int) -> CompiledAgentQp | None:
    """Return the compiled loop, or None without its library or without the daqp package at
    0.11 (the caller runs the Python loop; the kernel is then not loaded, and the controller's
    start-up line lists it only when it runs)."""
    daqp = _daqp_addresses()
    if daqp is None:  # not loaded at all, so the start-up line does not list it
        return None
    library = native.load_kernel("agentqp")
    if library is None:
        return None
    return CompiledAgentQp(library, daqp, n, rows)
