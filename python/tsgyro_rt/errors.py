"""Exception types of tsgyro-rt.

Every error a user can cause derives from :class:`TsgError`; the CLI turns it
into one line on stderr and exit code 2.
"""

from __future__ import annotations


class TsgError(Exception):
    """Base class of all errors that tsgyro-rt raises on purpose."""


class DesignError(TsgError):
    """A design file is missing, malformed, or holds an invalid value.

    The message names the file and the key (``[section].key``).
    """


class SynthesisError(TsgError):
    """The LMI problem is infeasible or the solver failed.

    The message names the rule and the constraint that failed.
    """


class VerificationError(TsgError):
    """Gains to be exported do not satisfy the design's eigenvalue regions."""


class InputError(TsgError):
    """A data file (CSV, header) given to a command is malformed."""


class BuildError(TsgError):
    """The C core could not be compiled for the requested configuration."""


__all__ = ["TsgError", "DesignError", "SynthesisError", "VerificationError", "InputError", "BuildError"]
