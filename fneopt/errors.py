"""Typed errors raised by fneopt.

Every error names what went wrong in terms a user can act on: the field and row of bad
input, the grain or constraint of an infeasible load, the backend and status of a failed solve.
The command line prints ``str(error)`` on one line and exits non-zero.
"""

from __future__ import annotations


class FneoptError(Exception):
    """Base class of every error fneopt raises on purpose."""


class NetworkError(FneoptError, ValueError):
    """Invalid contact-network input.

    Parameters
    ----------
    field
        The input field at fault, e.g. ``"contacts.i"`` or ``"grains.radius"``.
    message
        What is wrong with it.
    row
        The offending row (0-based, in input order), when one row is at fault.
    source
        Where the data came from (a file name), when known.
    """

    def __init__(self, field: str, message: str, row: int | None = None, source: str | None = None):
        self.field = field
        self.row = row
        self.source = source
        self.detail = message
        where = field if row is None else f"{field}[{row}]"
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}{where}: {message}")


class ModelError(FneoptError, ValueError):
    """A model cannot be built from the given options (e.g. a stress on an open box, mu < 0)."""


class NotAModelError(ModelError, TypeError, AttributeError):
    """A :class:`~fneopt.network.Network` (or another object) was given where a ForceModel is expected.

    Also a TypeError (the wrong type of argument) and an AttributeError (so ``hasattr`` stays False).
    """


def require_model(obj: object, where: str) -> None:
    """Raise :class:`NotAModelError` unless ``obj`` looks like a ForceModel or a conic problem.

    Raises
    ------
    NotAModelError
        ``obj`` has no equality rows (``A_eq``); for a Network the message says to build a model.
    """
    if hasattr(obj, "A_eq"):
        return
    kind = type(obj).__name__
    hint = " (build one with fneopt.build_model(network, mu=...))" if kind == "Network" else ""
    raise NotAModelError(f"{where} takes a ForceModel, got a {kind}{hint}")


class InfeasibleError(FneoptError):
    """No force network satisfies the imposed constraints.

    Parameters
    ----------
    message
        What was imposed and, where known, which grain or constraint is at fault.
    rows
        Labels of the constraint rows most implicated (from a Farkas certificate), if any.
    """

    def __init__(self, message: str, rows: tuple[str, ...] = ()):
        self.rows = rows
        text = f"infeasible: {message}"
        if rows:
            text += "; most implicated constraints: " + ", ".join(rows)
        super().__init__(text)


class UnsupportedProblemError(FneoptError):
    """The chosen backend cannot solve this problem class (e.g. HiGHS and a second-order cone)."""


class SolverError(FneoptError):
    """A backend did not return a usable answer (numerical trouble, iteration limit, ...)."""

    def __init__(self, backend: str, status: str, message: str = ""):
        self.backend = backend
        self.status = status
        text = f"solver {backend} failed with status {status}"
        if message:
            text += f": {message}"
        super().__init__(text)


class VerificationError(FneoptError):
    """A returned force network fails verification (residuals above tolerance)."""
