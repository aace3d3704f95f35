"""The error every layer raises for bad input, in a module of its own: the command line
catches it (exit 2) without importing the case schema, the models or numba first, so
`vpbi --help` starts in a fraction of a second."""


class CaseError(Exception):
    """Bad input: the message is complete and meant for the user (exit code 2)."""
