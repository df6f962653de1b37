"""Errors that the command line turns into a one-line reason and exit status 2."""


class BiroInputError(Exception):
    """Unusable input (file, parameter, option): the message names what and where."""
