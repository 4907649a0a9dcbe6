"""Exceptions of the numerical core.

Every error raised for bad input is an :class:`EsdiError`; the command-line
tools and the nodes print its message on one line instead of a trace.
They subclass builtins so that callers may also catch ``ValueError``.
"""


class EsdiError(Exception):
    """Base class of all errors that esdi_ros raises on purpose."""


class ParameterError(EsdiError, ValueError):
    """A parameter value is out of range, of the wrong type, or unknown.

    ``argument`` names the function argument at fault when the message begins with it
    (``region = ...: expected ...``): the command line maps it to its own flag
    (:func:`esdi_ros.cli.main`: ``--region ...``), so the core never names a flag."""

    def __init__(self, message: str = '', argument: str | None = None):
        super().__init__(message)
        self.argument = argument


class ScenarioError(ParameterError):
    """A scenario file cannot be read or fails validation (names file and key)."""


class ManifoldError(ParameterError):
    """A dither curve violates Section 4.1 (self-intersection, zero area, u' = 0)."""


class FieldDomainError(EsdiError):
    """The mass left the region where psi is defined (a ``grid`` field with
    ``outside: error``): the message names the position and the grid's extent."""
