"""Run directories: the trainer writes only into folders it made, and never deletes one.

API:
    MARKER                              the file that marks a folder as a mjx-cdpr-train run.
    check_run_dir(run_dir, init_from=None) -> Path   every refusal below, touching nothing (fit runs it
                                                     before it builds or writes anything).
    claim_run_dir(run_dir, init_from=None) -> Path   checks, creates and marks the run folder.
    discard_run(run_dir, init_from=None) -> Path     `--no-resume`: moves a run aside to
                                                     <name>.old-<timestamp> (returned) and says so.
    cannot_write(path) -> str | None                 why a folder cannot be created or written into (None: it
                                                     can); the commands' output folders are checked with it too.
    RunLock().hold(run_dir) / .release()             one writer per run folder: its marker locked (fcntl.flock)
                                                     while a trainer writes it; a killed process leaves no lock.
    run_config(run_dir, overrides=()) -> TrainConfig  a run's config.json (eval, export), one-line errors naming it.
    newest_run(root="runs") -> Path                  the run under root whose config.json was written last.
Refused with one line (ConfigError): the filesystem root, the home folder, the working directory and
its parents, a folder that holds the --init-from run, a file, a path under a file or in a folder that
cannot be written, and a non-empty folder that is not a run. A run is a folder with the marker, or (made
before the marker existed) with a whole config.json of this trainer and a checkpoints/ folder of its layout:
other tools write config.json and checkpoints/ too.
"""

from __future__ import annotations

import datetime
import json
import os
import pathlib

from train.run.config import ConfigError, is_complete_config

MARKER = ".mjx-cdpr-run"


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


def _protected(path: pathlib.Path) -> str | None:
    cwd = pathlib.Path.cwd().resolve()
    home = pathlib.Path.home().resolve()
    if path == pathlib.Path(path.anchor):
        return "the filesystem root"
    if path == home:
        return "the home folder"
    if path == cwd or path in cwd.parents:
        return "the working directory or one of its parents"
    return None


# What checkpoints/ holds in a run (train.run.checkpoint): orbax managers' step folders, and the saves set aside.
CHECKPOINT_FOLDERS = ("latest", "best", "superseded", "unreadable")


def _is_run(path: pathlib.Path) -> bool:
    if (path / MARKER).exists():
        return True
    if not ((path / "config.json").is_file() and (path / "checkpoints").is_dir()):
        return False
    try:  # a run made before the marker existed: its config.json is a whole one this trainer wrote
        tree = json.loads((path / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return is_complete_config(tree) and _is_checkpoints_layout(path / "checkpoints")


def _is_checkpoints_layout(folder: pathlib.Path) -> bool:
    """checkpoints/ as this trainer writes it: only CHECKPOINT_FOLDERS, and in latest/ and best/ only orbax saves
    (a step's folder holding its `meta`) and interrupted ones (*.orbax-checkpoint-tmp*)."""
    for entry in folder.iterdir():
        if entry.name not in CHECKPOINT_FOLDERS or not entry.is_dir():
            return False
        if entry.name in ("latest", "best"):
            for save in entry.iterdir():
                finished = save.name.isdigit() and (save / "meta").is_dir()
                if not (finished or ".orbax-checkpoint-tmp" in save.name):
                    return False
    return True


def _check(run_dir, init_from) -> pathlib.Path:
    path = pathlib.Path(run_dir).expanduser().resolve()
    name = os.fspath(run_dir)
    why = _protected(path)
    if why:
        raise ConfigError(f"out_dir={name!r} is {why}: give a folder of its own, e.g. out_dir=runs/my_run")
    if path.exists() and not path.is_dir():
        raise ConfigError(f"out_dir={name!r} is a file, not a folder: give a new or empty folder, or a run's folder")
    if init_from is not None:
        source = pathlib.Path(init_from).expanduser().resolve()
        if source == path or path in source.parents:
            raise ConfigError(
                f"out_dir={name!r} holds the --init-from run {os.fspath(init_from)!r}: "
                "give the new stage its own out_dir"
            )
    return path


def _check_writable(path: pathlib.Path, name: str):
    """The run folder (or the nearest folder above it that exists) must be a folder this process can write."""
    why = cannot_write(path)
    if why:
        raise ConfigError(f"out_dir={name!r} {why}")


def check_run_dir(run_dir, init_from=None) -> pathlib.Path:
    """Every refusal of claim_run_dir and discard_run, without creating, marking or moving anything."""
    path = _check(run_dir, init_from)
    if path.is_dir() and any(path.iterdir()) and not _is_run(path):
        raise ConfigError(
            f"out_dir={os.fspath(run_dir)!r} is a non-empty folder that is not a mjx-cdpr-train run "
            "(it is left untouched): give a new or empty folder"
        )
    _check_writable(path, os.fspath(run_dir))
    return path


def claim_run_dir(run_dir, init_from=None) -> pathlib.Path:
    """The run folder, created and marked; an existing folder must be a run (it is resumed)."""
    path = check_run_dir(run_dir, init_from)
    try:
        path.mkdir(parents=True, exist_ok=True)
        (path / MARKER).touch()
    except OSError as err:
        raise ConfigError(f"out_dir={os.fspath(run_dir)!r} cannot be written: {err.strerror}") from None
    return path


def discard_run(run_dir, init_from=None) -> pathlib.Path | None:
    """Moves an existing run out of the way (never deletes it); returns where it went (None: nothing there)."""
    path = _check(run_dir, init_from)
    if not path.exists() or (path.is_dir() and not any(path.iterdir())):
        return None
    if not _is_run(path):
        raise ConfigError(
            f"--no-resume: out_dir={os.fspath(run_dir)!r} is not a mjx-cdpr-train run; it is left untouched"
        )
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    target = path.with_name(f"{path.name}.old-{stamp}")
    suffix = 1
    while target.exists():
        target = path.with_name(f"{path.name}.old-{stamp}-{suffix}")
        suffix += 1
    try:
        os.replace(path, target)
    except OSError as err:
        raise ConfigError(f"--no-resume: cannot move out_dir={os.fspath(run_dir)!r} aside: {err.strerror}") from None
    print(f"[mjx-cdpr-train] --no-resume: moved the previous run {path} to {target}", flush=True)
    return target


class RunLock:
    """The run folders this process writes, each one's MARKER held under an exclusive fcntl.flock: a second trainer
    on the same out_dir is refused in one line. The kernel drops the lock with the process, however it ends."""

    def __init__(self):
        self._held = {}  # (st_dev, st_ino) of a marker -> its open file descriptor

    def hold(self, run_dir) -> None:
        """Locks run_dir's marker (nothing to lock: no marker yet); refused while another process holds it."""
        import fcntl

        marker = pathlib.Path(run_dir) / MARKER
        try:
            fd = os.open(marker, os.O_RDONLY)
        except FileNotFoundError:
            return
        key = (os.fstat(fd).st_dev, os.fstat(fd).st_ino)
        if key in self._held:
            os.close(fd)
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise ConfigError(
                f"out_dir={os.fspath(run_dir)!r} is being written by another mjx-cdpr-train process (one trainer "
                "per run folder): wait for it to end, or give another out_dir"
            ) from None
        self._held[key] = fd

    def release(self) -> None:
        for fd in self._held.values():
            os.close(fd)
        self._held.clear()


def run_config(run_dir, overrides=()):
    """The TrainConfig of a finished or running run (evaluation, export): its config.json in today's names
    (saved_config_tree), then dotted `overrides`. A config.json this trainer did not write is refused naming the
    file; a bad override names the key."""
    from policies.weights import read_json
    from train.run.config import TrainConfig, apply_overrides, saved_config_tree

    config_file = pathlib.Path(run_dir) / "config.json"
    if not config_file.is_file():
        raise ConfigError(f"--run {run_dir}: no config.json (not a mjx-cdpr-train run directory)")
    tree = saved_config_tree(read_json(config_file))
    try:
        TrainConfig.from_dict(tree)
    except ConfigError as err:
        raise ConfigError(f"--run {run_dir}: {config_file} is not a mjx-cdpr-train run's config: {err}") from None
    return TrainConfig.from_dict(apply_overrides(tree, overrides))


def newest_run(root="runs") -> pathlib.Path:
    """The run under `root` whose config.json was written last."""
    runs = sorted(pathlib.Path(root).glob("*/config.json"), key=lambda p: p.stat().st_mtime)
    if not runs:
        raise FileNotFoundError(f"no runs found under {root}/: pass --run <run dir>")
    return runs[-1].parent
