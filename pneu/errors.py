"""Error types a user can act on.

Every error a user's input can cause derives from :class:`UserError`; the CLI prints its message as
one line and exits with code 2 (nothing moves). Programming errors are left as ordinary exceptions.
"""


class UserError(Exception):
    """A mistake in the user's input (file, option, job). Printed as one line, exit code 2."""

    exit_code = 2


class ConfigError(UserError, ValueError):
    """The rig configuration is invalid. The message names the file and the key."""


class JobError(UserError, ValueError):
    """A job is invalid. The message names the layer / segment / point."""


class InputError(UserError, ValueError):
    """A planner input (CSV, STL, G-code, sample name) is invalid."""
