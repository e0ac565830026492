"""The base of every error that bad input can cause, so that callers can tell it from a bug.

Every exception the package raises for a user's file, parameter, option or message derives
from :class:`TissueSimError` (and, for old callers, from the built-in type it used to be:
``ValueError``, ``KeyError``, ``LookupError``, ``OSError``). The CLI and the nodes catch
only this base: they print the message and exit with status 2; anything else is a bug and
shows its traceback.
"""


class TissueSimError(Exception):
    """Bad input (a file, parameter, option or message), said in one clear message.

    The message names the file and line, the parameter or option, the value and what was
    expected.
    """


class ConfigurationError(TissueSimError, ValueError):
    """A setting (CLI option, node parameter, configuration field) outside its valid range."""


class UnknownNameError(TissueSimError, KeyError):
    """A model preset, effect or other name that is not in its catalog."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ''


class OutputError(TissueSimError, OSError):
    """An output file or folder that cannot be written."""
