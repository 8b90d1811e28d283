"""The one exception type for bad input: the CLI prints its message as one line and exits 2."""


class UserError(Exception):
    """Bad input from the user (a file, an option, a server): the message names the problem
    and the fix, on one line."""
