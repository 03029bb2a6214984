"""The one exception a `swarmctl` command raises for a user's mistake."""


class UserError(Exception):
    """Shown as one line on stderr, exit code 2."""
