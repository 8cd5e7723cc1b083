"""The assembled plant: arm (4) + actuators (5)-(7) + wall (1), and its RK4 integrator.

State layout (a contract inside hydroftc; use the slice helpers, never raw offsets)::

    x = [q (n) rad, qd (n) rad/s, P1 (n) Pa, P2 (n) Pa]

Right-hand side::

    q'  = qd
    qd' = M^-1 (tau_act + J^T F_ext - C qd - G - D qd - tau_dist)          (4), (5)
    P'  = chamber continuity with valve flows                                (6), (7)

The valve input ``u`` (V, one per joint) is held constant over a step (zero-order hold).

Pressure limits. A chamber pressure cannot fall below the cavitation floor ``p_min`` (the
oil's vapour pressure; dissolved-air release is not modelled) nor rise above the port
relief ``p_max``. The right-hand side stops a pressure at a limit (`nb_chamber_rates`);
because an RK4 step can still step past a limit between evaluations, the step ends with a
projection onto ``[p_min, p_max]``, so every state it returns is physical and the bounds
check in the kernel can be exact.

The implementation is the engine's (`hydroftc.engine.physics`: ``plant_rhs``, ``rk4_step``
on the flat arrays of `hydroftc.engine.layout`, and the code generated from it); this
module keeps the state layout.
"""

from __future__ import annotations

__all__ = ["state_slices"]


def state_slices(n: int) -> dict[str, slice]:
    """Named slices of the plant state vector."""
    return {"q": slice(0, n), "qd": slice(n, 2 * n), "p1": slice(2 * n, 3 * n),
            "p2": slice(3 * n, 4 * n)}
