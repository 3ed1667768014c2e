"""Errors the user can fix (the CLI prints them as one line and exits 2), and exit codes.

Every command returns one of the exit codes below; they are written here once.
"""

EXIT_OK = 0             # the command did what it was asked, and the run is ok
EXIT_FAILED = 1         # the run failed: diverged, a node died, data lost, a clause failed
EXIT_USAGE = 2          # bad input: config, bag, arguments (a UsageError)
EXIT_INTERRUPTED = 130  # SIGINT (128 + 2), every process stopped
EXIT_TERMINATED = 143   # SIGTERM (128 + 15), every process stopped


class UsageError(Exception):
    """Bad input from the user: a config key, a bag path, an argument."""
