"""rotlearn's own exceptions for a user's mistake, and the statuses a failed run records.

A :class:`ConfigError` is raised where a user's input (a config value, an option, a registered name)
is checked: the command line prints its message alone and the failed run's metrics.json says
``"status": "invalid_config"``. Its subclasses are also the built-in exception Python uses for the
same mistake (``TypeError`` for an unexpected keyword, ``KeyError`` for a missing name), so code that
catches those keeps working. A ``TypeError`` or ``KeyError`` that is not a :class:`ConfigError` is a
bug and keeps its traceback (:mod:`rotlearn.sweep`). This module imports nothing.
"""

#: ``metrics.json`` ``status`` of a run whose set-up found a mistake in its config (nothing trained).
INVALID_CONFIG = "invalid_config"
#: ``metrics.json`` ``status`` of a run that failed otherwise (during training, or a bug).
FAILED = "failed"
#: The statuses of a failure record; a metrics.json without a ``status`` is a finished run.
FAILURE_STATUSES = (FAILED, INVALID_CONFIG)


class ConfigError(ValueError):
    """A config value, option or name that is not valid (the message names the key and what is allowed)."""


class UnknownOptionError(ConfigError, TypeError):
    """A component was given an option it does not take."""


class UnknownNameError(ConfigError, KeyError):
    """A name that is not registered (the message lists the valid ones)."""

    def __str__(self) -> str:
        return str(self.args[0])
