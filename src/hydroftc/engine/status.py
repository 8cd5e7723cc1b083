"""Run status of the closed loop: one integer code per outcome, one message per code.

The compiled kernel writes ``int(Status.X)`` into its status buffer; the runner turns the
code into ``Status``, its `message` and the Dataset variables ``status`` (code),
``message`` (text) and ``t_fail`` (s, NaN when the run completed) over ``variant``.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["Status"]


class Status(IntEnum):
    """Outcome of one variant's run (the value is what the kernel stores)."""

    OK = 0
    NONFINITE = 1
    BOUNDS = 2
    IK = 3
    MASS = 4
    INTERRUPTED = 5  # set by the runner only (Ctrl-C between kernel chunks)
    ESTIMATOR = 6  # an estimator's step returned a code that is no other Status

    @classmethod
    def of(cls, code: int) -> Status:
        """The Status of a kernel code (an unknown code, from a plug-in estimator: ESTIMATOR)."""
        try:
            return cls(int(code))
        except ValueError:
            return cls.ESTIMATOR

    @property
    def message(self) -> str:
        """One line saying what happened (the runner appends when and which state)."""
        return _MESSAGES[self]

    @property
    def label(self) -> str:
        """Short word for tables and ``ds.attrs["status"]``: ok, diverged, interrupted."""
        if self is Status.OK:
            return "ok"
        return "interrupted" if self is Status.INTERRUPTED else "diverged"


_MESSAGES = {
    Status.OK: "completed",
    Status.NONFINITE: "non-finite state",
    Status.BOUNDS: "physical bounds left",
    Status.IK: "inverse kinematics failed (target out of reach)",
    Status.MASS: "mass matrix not positive definite",
    Status.INTERRUPTED: "interrupted",
    Status.ESTIMATOR: "the estimator's step reported a failure",
}
