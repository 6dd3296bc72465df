"""The one exception root. The CLI maps every ``NavtoolError`` to a one-line message and
exit code 2; anything else is a bug and keeps its traceback."""


class NavtoolError(Exception):
    """Base of all expected, user-facing errors. The message says what is wrong and what to do."""


class InputError(NavtoolError):
    """A file is missing, unreadable, truncated or of an unknown format."""


class DataError(NavtoolError):
    """The data read are unusable as they are: NaN, wrong units, time going backwards, gaps."""


class TopicError(NavtoolError):
    """A required topic/stream is absent, ambiguous, or a named topic does not exist."""


class ConfigError(NavtoolError):
    """A mapping, configuration or calibration file is invalid."""


class CalibrationError(NavtoolError):
    """The data do not support the requested calibration (too few poses, no static segment)."""
