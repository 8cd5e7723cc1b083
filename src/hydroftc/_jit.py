"""The one numba decorator of hydroftc's compiled code.

``error_model="numpy"`` lets divisions follow IEEE rules instead of raising (no branch per
division in the inner loop; a division by zero shows up as a non-finite state, which the
kernel reports); ``cache=True`` keeps later starts fast.
"""

import numba as nb

jit = nb.njit(cache=True, nogil=True, error_model="numpy")
