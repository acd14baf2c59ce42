"""User-facing errors.

An :class:`RmtlError` is a problem the user can fix (a bad config value, missing weights, no GL
backend). The CLI prints its message as one line and exits with code 2, never a traceback.
"""


class RmtlError(Exception):
    """A one-line, user-fixable error. The message says what is wrong and how to fix it."""


class ConfigError(RmtlError):
    """A config key or value is invalid; the message names the key."""


class RenderError(RmtlError):
    """Rendering failed or produced blank frames (usually a GL backend problem)."""


class WeightsError(RmtlError):
    """VLM weights could not be loaded (offline, wrong name, missing local file)."""


class ScorerError(RmtlError):
    """The background VLM scorer failed (the cause is chained); the CLI exits with 1: the run
    keeps its last checkpoint and resumes from it."""


class FilesystemError(RmtlError):
    """The filesystem refused a write (full, read-only, permissions); the CLI exits with 1."""


class ClusterError(RmtlError):
    """The Ray cluster named by ``--address`` or ``RAY_ADDRESS`` does not answer; the CLI exits
    with 1 (the environment, not the input)."""
