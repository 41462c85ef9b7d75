"""How Python calls the hand-written C kernels (``condense.c``, ``agentqp.c``) through ctypes:
a kernel function with its C signature, and the addresses of a call's array arguments.

Shared by :mod:`cnmpc_node.assembly` and :mod:`cnmpc_node.agent_qp`; no I/O.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np


def kernel_function(
    library: ctypes.CDLL | None, name: str, restype: Any, argtypes: list[Any]
) -> Any:
    """The kernel's function ``name`` with its C signature, or None without the library."""
    if library is None:
        return None
    function = getattr(library, name)
    function.restype, function.argtypes = restype, argtypes
    return function


class KernelArguments:
    """The addresses of one kernel call's array arguments, each made C-contiguous of its
    dtype; an argument that is the very array of the call before keeps its address.

    ``ndarray.ctypes`` costs about 1 us an array, and a solve passes some fifty, most of them
    the same buffers again (the pairs, the QP and row buffers, an iteration's radii). An
    array's data never moves, so the address of an array passed as it was (no copy) holds as
    long as the array is referenced, here until the slot sees another one; a copy made for
    an argument is held until then too, and is never reused (its source could change).
    """

    def __init__(self, *dtypes: Any) -> None:
        self._dtypes = dtypes
        self._seen: list[Any] = [None] * len(dtypes)
        self._held: list[Any] = [None] * len(dtypes)
        self._at = [0] * len(dtypes)
        self.strides = [0] * len(dtypes)
        """The first stride [bytes] of each argument as passed (its rows' step)."""

    def __call__(self, *arrays: Any) -> list[int]:
        at = self._at
        for slot, array in enumerate(arrays):
            if array is self._seen[slot]:
                continue
            contiguous = np.ascontiguousarray(array, dtype=self._dtypes[slot])
            self._seen[slot] = array if contiguous is array else None
            self._held[slot] = contiguous
            at[slot] = contiguous.ctypes.data
            self.strides[slot] = contiguous.strides[0] if contiguous.ndim else 0
        return at
