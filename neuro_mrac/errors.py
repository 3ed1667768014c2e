"""Errors the user can fix; the CLI prints them as one line and exits 2."""


class UsageError(Exception):
    """Bad input from the user: a config key, a bag path, an argument."""
