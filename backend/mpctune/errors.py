"""The project's exception hierarchy.

Every error the project raises on purpose derives from :class:`MpctuneError`; the specific
subclasses also derive from the built-in they refine, so ``except ValueError`` keeps working
for callers that do not know this package.  The API maps them to 4xx responses.
"""


class MpctuneError(Exception):
    """Root of all errors raised by mpctune on purpose."""


class InvalidInputError(MpctuneError, ValueError):
    """An argument is malformed: wrong shape, NaN, out of its documented range."""


class OutOfEnvelopeError(InvalidInputError):
    """An operating point or actuator position lies outside the model's validated envelope."""


class UnreachableReferenceError(InvalidInputError):
    """No steady state within the input bounds produces the requested reference."""


class ConvergenceError(MpctuneError, RuntimeError):
    """A numerical solve (root, steady state, QP) did not converge."""


class WeightsError(InvalidInputError):
    """MPC weights that are not symmetric or not of the required definiteness."""


class FeatureSetMismatchError(MpctuneError, ValueError):
    """A cost model was trained on another feature set than the one it is asked to score."""


class NotFoundError(MpctuneError, LookupError):
    """A stored object does not exist."""


class ConflictError(MpctuneError):
    """A request conflicts with stored state (duplicate key with other content, bad transition)."""


class PermissionDeniedError(MpctuneError, PermissionError):
    """The caller's role does not allow the action."""
