"""What the console scripts share: bad input ends the program with one line on stderr and exit status 2.

Every script's `main` is decorated with :func:`command`. A :class:`~aerobat_drake.config.ConfigError`
(an unknown key, a wrong type, an out-of-range value, YAML that does not parse; its message names the
field and the file) or a file that cannot be opened (its message names the path) then prints

    <program>: error: <message>

to stderr and exits with status 2, the status of argparse's own usage errors, instead of a traceback.
Any other exception is a bug or a failed run, and keeps its traceback.
"""

import functools
import os
import sys

from aerobat_drake.config import ConfigError

BAD_INPUT_STATUS = 2
"""Exit status of a program given bad input (as for argparse's usage errors)."""


def one_line(message: str) -> str:
    """`message` with its line breaks and runs of white space collapsed into single spaces."""
    return " ".join(str(message).split())


def exit_with_error(message: str, program: str | None = None):
    """Prints "<program>: error: <message>" as one line to stderr and exits with BAD_INPUT_STATUS.
    `program` defaults to the running program's name, as argparse's does."""
    program = program or os.path.basename(sys.argv[0])
    print(f"{program}: error: {one_line(message)}", file=sys.stderr)
    raise SystemExit(BAD_INPUT_STATUS)


FILE_ERRORS = (FileNotFoundError, IsADirectoryError, NotADirectoryError, PermissionError)
"""The errors of a file that cannot be opened (read or written) as asked."""


def file_error_message(error: OSError) -> str:
    """'<path>: <reason>' for an error about a file, e.g. 'scenario.yaml: No such file or directory' (or the
    error's own message if it names no file)."""
    if error.filename is None:
        return str(error)
    return f"{error.filename}: {error.strerror or type(error).__name__}"


def command(main):
    """Decorates a console script's entry point so that bad input ends it with one line and status 2.

    Catches :class:`ConfigError` and the errors of FILE_ERRORS (a missing scenario, a folder given for a
    file, a path that cannot be written); everything else propagates unchanged.
    """
    @functools.wraps(main)
    def entry_point(*args, **kwargs):
        try:
            return main(*args, **kwargs)
        except ConfigError as e:
            message = str(e)
        except FILE_ERRORS as e:
            message = file_error_message(e)
        exit_with_error(message)

    return entry_point
