"""Error types shared by the library and the command line.

`InputError` is raised for bad user input (a file, an argument, an array); the CLI turns it into a one-line
message naming the input and exit code 2, never a traceback.
"""


class InputError(ValueError):
    """Bad user input. The message names the input and the problem in one line."""
