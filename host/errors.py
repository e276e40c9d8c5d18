"""Errors a user can act on.

Every error that is the user's to fix (a missing file, a malformed line, an unknown device, a
parameter out of range) is raised as a subclass of :class:`LsdflowError`. The command line catches
exactly these, prints ``lsdflow: error: <message>`` and exits with status 2, without a traceback.
Anything else is a bug and keeps its traceback.
"""
from __future__ import annotations


class LsdflowError(Exception):
    """Base class of all user-facing errors (exit status 2 on the command line)."""


class InputError(LsdflowError):
    """A file, folder or field of the input is missing or malformed. The message names it."""


class CalibrationError(InputError):
    """A camera calibration file or preset is invalid."""


class DeviceError(LsdflowError):
    """No usable OpenCL device, or the requested one does not exist."""


class ParamError(LsdflowError):
    """A tunable parameter or a tuning-result file is out of its documented range."""


class ChannelError(RuntimeError):
    """A dataflow channel overflowed or was read past its end (a bug in a pipeline, not user input)."""
