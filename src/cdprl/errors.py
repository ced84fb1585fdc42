"""Expected failures: each carries a one-line message naming the file/key and the problem."""


class CdprlError(Exception):
    """An expected failure (bad input file or config, failed match, infeasible trajectory).

    The CLI prints ``cdprl COMMAND: error: MESSAGE`` and exits 1, without a traceback.
    """


class NonFiniteError(CdprlError):
    """A NaN or infinite action or observation at a policy boundary (never passed on to the plant)."""
