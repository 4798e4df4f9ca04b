"""The planning layer's error tree.

::

    PlanningError
     ├── InvalidPart (ValueError)        a part description that cannot be a rigid polygon part
     │    └── ToleranceModelInvalid  a toleranced part outside the ch. 6 model's assumptions
     ├── InvalidParameters (ValueError)  sensor / planner parameters out of range
     ├── InvalidPlan                     a plan that fails when its pushes are simulated
     ├── NotExecutable                   a plan this station's fence cannot execute
     │                                   (in :mod:`planning.orienting.execution`)
     ├── SearchBudgetExceeded            planning stopped at a budget (nodes, time, memory)
     └── NoPlanExists                    the problem is well posed but has no solution;
          │                              ``reason`` says what a person can change
          ├── NotRecognizable            several parts that no plan can tell apart
          └── SymmetricClass             a variational class holding a symmetric instance

Every message names the offending item and what was expected. Callers that read
files (``celld``) add the file name and key; this layer never does I/O.
"""

from __future__ import annotations

__all__ = [
    "InvalidParameters",
    "InvalidPart",
    "InvalidPlan",
    "NoPlanExists",
    "NotRecognizable",
    "PlanningError",
    "SearchBudgetExceeded",
    "SymmetricClass",
    "ToleranceModelInvalid",
]


class PlanningError(Exception):
    """Base of every error raised by ``planning``."""


class InvalidPart(PlanningError, ValueError):
    """A part description that cannot be used (bad outline, centre of mass, goal edge...)."""


class InvalidParameters(PlanningError, ValueError):
    """Sensor or planner parameters out of their valid range."""


class InvalidPlan(PlanningError):
    """A plan whose simulated execution fails (an incomplete push, a roll, a violated
    constraint); the message names the step and the condition."""


class NoPlanExists(PlanningError):
    """No plan satisfies the request; ``reason`` is one actionable line."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class NotRecognizable(NoPlanExists):
    """A set of parts that no plan can orient and tell apart (Lemma 5.7 / Theorem 5.8)."""


class ToleranceModelInvalid(InvalidPart):
    """A toleranced part that violates an assumption of the shape-uncertainty model (§6.1).

    Intersecting vertex or centre-of-mass discs, instances that can turn nonconvex, an
    inner vertex that could reach the hull, tolerances too large for the analysis.
    """


class SymmetricClass(NoPlanExists):
    """The variational class contains a symmetric instance, which no plan can orient (§6.6)."""


class SearchBudgetExceeded(PlanningError):
    """An exact search generated more state sets than its budget (``max_nodes``).

    Not a verdict: a plan may still exist. The message says what to try (a polynomial
    planner, or a larger ``[planner] min_action_range_deg`` so fewer actions remain).
    ``nodes`` is the work done, ``max_nodes`` the budget; ``budget`` names the budget
    that ran out: ``"max_nodes"``, ``"max_seconds"`` or ``"max_memory_mb"``.
    """

    def __init__(self, message: str, *, nodes: int, max_nodes: int,
                 budget: str = "max_nodes") -> None:
        super().__init__(message)
        self.nodes = nodes
        self.max_nodes = max_nodes
        self.budget = budget
