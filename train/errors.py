"""One-line errors for the command lines: a user's mistake ends in one line naming the input (and what
would be valid), not a traceback; `--debug` shows the traceback instead.

    one_line(err) -> str
    run_cli(run, args, errors, *, code=1, prog=None) -> run(args)'s return value
"""

from __future__ import annotations

import sys


def one_line(err: BaseException) -> str:
    """The message of an error on one line (a KeyError's own text, not its repr)."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    return " ".join(text.split()) or type(err).__name__


def run_cli(run, args, errors: tuple, *, code: int = 1, prog: str | None = None):
    """run(args), with `errors` turned into `[prog: ]error: <one line>` and exit status `code`."""
    if getattr(args, "debug", False):
        return run(args)
    try:
        return run(args)
    except errors as err:
        message = f"{prog + ': ' if prog else ''}error: {one_line(err)}"
        if code == 1:
            raise SystemExit(message) from None
        print(message, file=sys.stderr)
        raise SystemExit(code) from None
