"""The one error type a user mistake raises: the CLI prints it as one line and exits 2."""


class UsageError(Exception):
    """Bad input from the user (arguments, files, configs).

    The message is one line that names the problem and the fix; the CLI prints it
    without a traceback and exits with code 2.
    """
