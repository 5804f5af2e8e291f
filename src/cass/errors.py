"""Exceptions for bad user input. The CLI prints these as one line, without a traceback."""


class InputError(ValueError):
    """A file, key, argument or value given to cass is not what was expected.

    The message always names the offending file/key/argument and what was expected.
    """
