"""Errors of the analysis: one base class, so that a caller maps every analysis failure at once.

`InvalidParameter` is a value the caller gave that a function cannot use (it names the
parameter, the value and the rule); the others are data that cannot be read or analysed.
"""
from __future__ import annotations


class AnalysisError(Exception):
    """Base of every error the analysis raises; `option` names the parameter at fault, if any."""

    def __init__(self, message: str, option: str | None = None):
        super().__init__(message)
        self.option = option


class InvalidParameter(AnalysisError, ValueError):
    """A parameter value outside its rule: `parameter`, `value` and `rule` say which and why."""

    def __init__(self, parameter: str, value, rule: str, message: str | None = None):
        self.parameter, self.value, self.rule = parameter, value, rule
        super().__init__(message or f"{parameter} = {value!r}: {rule}", option=parameter)


class DumpFormatError(AnalysisError, ValueError):
    """A dump file that cannot be read as LIGGGHTS writes it; the message names file and frame."""


class IngestError(AnalysisError):
    """Input that cannot be ingested; the message names the path and what is wrong."""


class RenderError(AnalysisError, RuntimeError):
    """Off-screen rendering is not available on this machine."""
