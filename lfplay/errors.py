"""The one error type that lfplay raises for bad input."""


class Error(ValueError):
    """Bad input: a file, field, argument or value that lfplay cannot use.

    The message names the file, field or value and says what was expected.
    """
