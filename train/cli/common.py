"""What the command lines share: a parser whose usage mistakes are one line, the persistent compile cache, and
one-line errors: a user's mistake ends in one line naming the input (and what would be valid), not a traceback;
`--debug` shows the traceback instead. Exit status 1 (argparse's usage mistakes: 2; Ctrl-C: one line, 130).

    OneLineParser(...)                      argparse with a usage mistake told in one line
    enable_compile_cache()                  the persistent XLA cache under ~/.cache/mjx_cdpr_jax
    one_line(err) -> str
    run_cli(run, args, errors, *, prog=None) -> run(args)'s return value
    one_line_warning(...)                   warnings.formatwarning of the commands: `warning: <one line>`
    path_option(flag, value) -> Path | None    a path option, ~ expanded; an empty one is an error
    at_least(lo)                            an argparse type: an int >= lo
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

INTERRUPTED = 130  # the exit status of a command stopped by Ctrl-C (128 + SIGINT)


class OneLineParser(argparse.ArgumentParser):
    """argparse with a usage mistake told in one line (exit code 2) instead of the whole usage block."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def enable_compile_cache():
    """Persistent XLA cache, so re-running a command (e.g. to resume) skips the multi-minute CPU compile."""
    import jax

    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", os.path.expanduser("~/.cache/mjx_cdpr_jax"))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)


def one_line(err: BaseException) -> str:
    """The message of an error on one line (a KeyError's own text, not its repr)."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    return " ".join(text.split()) or type(err).__name__


def one_line_warning(message, category, filename, lineno, line=None) -> str:
    """A warning as the commands print it: `warning: <one line>` (not Python's file, line and source line)."""
    return f"warning: {one_line(message if isinstance(message, BaseException) else Warning(message))}\n"


def run_cli(run, args, errors: tuple, *, prog: str | None = None):
    """run(args), with `errors` turned into `[prog: ]error: <one line>` and exit status 1, and warnings one line
    each (one_line_warning)."""
    import warnings

    if getattr(args, "debug", False):
        return run(args)
    formatwarning, warnings.formatwarning = warnings.formatwarning, one_line_warning
    try:
        return run(args)
    except errors as err:
        raise SystemExit(f"{prog + ': ' if prog else ''}error: {one_line(err)}") from None
    except KeyboardInterrupt as err:  # Ctrl-C: one line, exit status 130 (128 + SIGINT), as a shell reports it
        print(f"{prog + ': ' if prog else ''}{one_line(err) if str(err) else 'interrupted (Ctrl-C)'}", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # The command's files are closed (its finally blocks ran); exiting now does not wait for device work still
        # in flight, which a normal interpreter exit does (until a second Ctrl-C).
        os._exit(INTERRUPTED)
    finally:
        warnings.formatwarning = formatwarning


def at_least(lo: int):
    """An argparse type: an int >= lo (a mistake names the flag, in argparse's one line)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if value < lo:
            raise argparse.ArgumentTypeError(f"{value} is invalid: must be an int >= {lo}")
        return value

    return parse


def path_option(flag: str, value) -> pathlib.Path | None:
    """A path given on the command line, with ~ expanded (None: not given). An empty one is an error, not the
    default taken silently."""
    if value is None:
        return None
    if not str(value).strip():
        raise ValueError(f"{flag} {str(value)!r} is empty: give a path, or drop {flag} for its default")
    return pathlib.Path(value).expanduser()
