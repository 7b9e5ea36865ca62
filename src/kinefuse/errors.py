"""Error types shared by the library and the command line.

`InputError` is raised for bad user input (a file, an argument, an array); the CLI turns it into a one-line
message naming the input and exit code 2, never a traceback (`exit_on_input_error` does the same for the
`python -m` tools).
"""

import sys
from contextlib import contextmanager


class InputError(ValueError):
    """Bad user input. The message names the input and the problem in one line."""


@contextmanager
def exit_on_input_error(prog: str):
    """An InputError inside is printed as one line, `prog: error: ...`, and exits with code 2 (as the kinefuse
    command line does)."""
    try:
        yield
    except InputError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
