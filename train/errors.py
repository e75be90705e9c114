"""One-line errors for the command lines: a user's mistake ends in one line naming the input (and what
would be valid), not a traceback; `--debug` shows the traceback instead. Exit status 1 (argparse's usage
mistakes: 2).

    one_line(err) -> str
    run_cli(run, args, errors, *, prog=None) -> run(args)'s return value
    path_option(flag, value) -> Path | None    a path option, ~ expanded; an empty one is an error
    cannot_write(path) -> str | None          why a folder cannot be created or written into (None: it can)
"""

from __future__ import annotations

import os
import pathlib


def one_line(err: BaseException) -> str:
    """The message of an error on one line (a KeyError's own text, not its repr)."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    return " ".join(text.split()) or type(err).__name__


def run_cli(run, args, errors: tuple, *, prog: str | None = None):
    """run(args), with `errors` turned into `[prog: ]error: <one line>` and exit status 1."""
    if getattr(args, "debug", False):
        return run(args)
    try:
        return run(args)
    except errors as err:
        raise SystemExit(f"{prog + ': ' if prog else ''}error: {one_line(err)}") from None


def path_option(flag: str, value) -> pathlib.Path | None:
    """A path given on the command line, with ~ expanded (None: not given). An empty one is an error, not the
    default taken silently."""
    if value is None:
        return None
    if not str(value).strip():
        raise ValueError(f"{flag} {str(value)!r} is empty: give a path, or drop {flag} for its default")
    return pathlib.Path(value).expanduser()


def cannot_write(path) -> str | None:
    """Why the folder `path` cannot be created or written into, as the end of a sentence naming it (None: it
    can): it is a file, the nearest part of it that exists is a file, or that part may not be written."""
    path = pathlib.Path(path)
    existing = next(p for p in (path, *path.parents) if p.exists())
    if not existing.is_dir():
        where = "" if existing == path else f"cannot be created: {existing} "
        return f"{where}is a file, not a folder"
    if not os.access(existing, os.W_OK | os.X_OK):
        return f"cannot be written: no write permission on {existing}"
    return None
