"""The numba decorators of hydroftc's compiled code.

``error_model="numpy"`` lets divisions follow IEEE rules instead of raising (no branch per
division in the inner loop; a division by zero shows up as a non-finite state, which the
kernel reports); ``cache=True`` keeps later starts fast.

``jit`` inlines at numba-IR level (``inline="always"``): the building blocks take named
tuples of arrays (parameters, work buffers), and a real call would incref and decref every
array in them (measured: an RNEA pass costs 0.46 us as a call, 0.16 us inlined). Only the
closed-loop kernel and the benchmark loops are real calls (``jit_entry``).

``jit_parallel`` (``parallel=True``) is for the batched entry point only
(`hydroftc.engine.kernel.run_batch`: ``prange`` over independent runs); it is compiled
only when called, so a single run never pays for it.
"""

import numba as nb

jit = nb.njit(cache=True, nogil=True, error_model="numpy")
jit_inline = nb.njit(cache=True, nogil=True, error_model="numpy", inline="always")
jit_entry = jit
jit_parallel = nb.njit(cache=True, nogil=True, error_model="numpy", parallel=True)
