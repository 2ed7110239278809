"""One exception type for mistakes a user can fix; the CLI prints its message without a traceback."""


class TinyRLError(Exception):
    """A clear message saying what was wrong and what to do. ``exit_code`` is what the CLI returns."""

    exit_code = 2


class DivergedError(TinyRLError):
    """A loss or a network output became NaN or inf: training stops, the last good checkpoint stays."""

    exit_code = 3
