"""Exceptions raised by eic-drake.

Every user-facing problem (a bad URDF, a wrong partition, a non-positive gain, a
corrupted model file, ...) raises a subclass of :class:`EicError` whose message
names the problem. The command line prints that message on one line and exits 2
(:class:`DiskFullError`: exit 1). Classes, exit codes and run statuses are listed in
docs/errors.md.
"""


class EicError(Exception):
    """Base class of all errors that name a user's problem."""


class RobotDescriptionError(EicError):
    """A robot description (URDF) cannot be found, parsed or used."""


class PartitionError(EicError):
    """The actuated/unactuated partition is invalid for the requested use."""


class ConfigurationError(EicError):
    """An option, gain, rate or scenario key is invalid."""


class ModelError(EicError):
    """A dynamics model (nominal, GP, coordinate change) violates its conditions."""


class ModelFileError(EicError):
    """A saved model file is missing, corrupted or belongs to another platform."""


class SignalError(EicError):
    """A signal entering a block (e.g. a controller's estimated state) is not finite."""


class DiskFullError(EicError):
    """An output could not be written because the disk is full (``ENOSPC``); partial files are removed."""
