"""Soak: training killed with SIGKILL at seeded random points (mid-save included), resumed in a fresh process
each time, ends with the parameters and metrics.jsonl of a run that was never interrupted.

Each process is tests/soak_train.py (the tiny policy on the pure-JAX stand-in env, a checkpoint after every
update). Kill points are events, not wall-clock times, drawn from a seeded generator: while the process
starts up (a random delay), a random delay after its k-th new metrics line (between or during an update's
save), or while its k-th save's `*.orbax-checkpoint-tmp*` folder exists (the save is held open for
--save-delay seconds between writing its files and the rename, so the kill lands inside it).

About 60 s (70-90 s on the 2-core CPU): six processes one after another (the reference, one per kill, the last
to the end), each importing JAX and loading its programs (about 5 s) before its first update; a fresh process per
kill is what the check is about: in start-up, after an update and mid-save (twice: a save after a killed one)."""

import json
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import assert_records_match
from soak_train import NUM_UPDATES

from train.run.checkpoint import load_params
from train.run.metrics import read_metrics

pytestmark = pytest.mark.slow

SCRIPT = pathlib.Path(__file__).with_name("soak_train.py")
SEED = 20261216
SAVE_DELAY = 0.4
KINDS = ("save", "update", "startup", "save")  # each kill is a fresh process: about 20 s on 2 cores


def _start(run_dir, log):
    return subprocess.Popen(
        [sys.executable, str(SCRIPT), str(run_dir), "--save-delay", str(SAVE_DELAY)],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )


def _lines(run_dir) -> int:
    path = run_dir / "metrics.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def _tmp_saves(run_dir) -> set:
    """The open saves, as (folder name, inode): orbax reuses a step's temporary name when it saves that step again."""
    found = set()
    for p in (run_dir / "checkpoints" / "latest").glob("*.orbax-checkpoint-tmp*"):
        try:
            found.add((p.name, p.stat().st_ino))
        except FileNotFoundError:  # renamed into place meanwhile
            pass
    return found


def _kill_at(proc, run_dir, kind, rng) -> str:
    """Waits for the event `kind` in this process, then SIGKILLs it; returns what it hit."""
    began, lines, stale = time.monotonic(), _lines(run_dir), _tmp_saves(run_dir)
    if kind == "startup":
        delay = rng.uniform(0.5, 6.0)
        target = lambda: time.monotonic() - began >= delay
    elif kind == "update":
        count, delay = rng.randint(1, 2), rng.uniform(0.0, 1.0)
        reached = []

        def target():
            if not reached and _lines(run_dir) >= lines + count:
                reached.append(time.monotonic())
            return bool(reached) and time.monotonic() - reached[0] >= delay
    else:  # "save": while this process's count-th save is open
        count, seen = rng.randint(1, 2), set()

        def target():
            open_now = _tmp_saves(run_dir) - stale
            seen.update(open_now)
            return len(seen) >= count and bool(open_now)

    while proc.poll() is None:
        if target():
            mid_save = bool(_tmp_saves(run_dir) - stale)
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            return f"{kind} (mid-save)" if mid_save else kind
        time.sleep(0.005)
    return f"{kind}: the process ended first (rc {proc.returncode})"


def _run_to_end(run_dir, log):
    proc = _start(run_dir, log)
    assert proc.wait(timeout=240) == 0, pathlib.Path(log.name).read_text()[-3000:]
    log.write("\n=== soak: ran to the end\n")
    log.flush()


def test_sigkill_at_random_points_then_resume_equals_an_uninterrupted_run(tmp_path):
    rng = random.Random(SEED)
    run, hits = tmp_path / "killed", []
    with open(tmp_path / "reference.log", "w") as ref_log, open(tmp_path / "killed.log", "w") as log:
        # First, to its end: it fills the compile cache, so the killed processes start in seconds (the kill points
        # are events, so the order changes none of them).
        reference = _start(tmp_path / "reference", ref_log)
        assert reference.wait(timeout=240) == 0, (tmp_path / "reference.log").read_text()[-3000:]
        for kind in KINDS:
            proc = _start(run, log)
            hits.append(_kill_at(proc, run, kind, rng))
            log.write(f"\n=== soak: killed at {hits[-1]}\n")
            log.flush()
        _run_to_end(run, log)
    text = (tmp_path / "killed.log").read_text()
    assert "soak: done" in text, text[-3000:]
    print("soak kills:", hits)
    assert not any("ended first" in h for h in hits), hits
    assert sum("mid-save" in h for h in hits) >= 2, hits

    want, want_meta = load_params(tmp_path / "reference")
    have, have_meta = load_params(run)
    assert have_meta["update"] == want_meta["update"] == NUM_UPDATES - 1
    assert have.keys() == want.keys()
    for name in want:
        np.testing.assert_allclose(np.asarray(have[name]), np.asarray(want[name]), rtol=1e-5, atol=1e-7, err_msg=name)

    got = read_metrics(run)
    assert [r["update"] for r in got] == list(range(NUM_UPDATES))
    assert_records_match(read_metrics(tmp_path / "reference"), got, rtol=1e-5, atol=1e-7)
    config, reference_config = (json.loads((d / "config.json").read_text()) for d in (run, tmp_path / "reference"))
    assert dict(config, out_dir=None) == dict(reference_config, out_dir=None)


def test_ctrl_c_mid_run_is_one_line_exit_130_and_resumes_exactly(tmp_path):
    """Issue 39, item 11: SIGINT (Ctrl-C) after a few updates ends the process in seconds with one line naming the
    run and the update it resumes after, exit status 130, no traceback; the same command then runs to the end and
    matches an uninterrupted run. 40-60 s on the 2-core CPU (three processes: the reference, the interrupted one,
    the resume)."""
    with open(tmp_path / "reference.log", "w") as ref_log:
        _run_to_end(tmp_path / "reference", ref_log)
    run = tmp_path / "interrupted"
    with open(tmp_path / "interrupted.log", "w") as log:
        proc = _start(run, log)
        while proc.poll() is None and _lines(run) < 3:
            time.sleep(0.01)
        assert proc.poll() is None, (tmp_path / "interrupted.log").read_text()[-3000:]
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
        began = time.monotonic()
        rc = proc.wait(timeout=60)
        took = time.monotonic() - began
    out = (tmp_path / "interrupted.log").read_text()
    assert rc == 130, (rc, out[-3000:])
    assert took < 30, took
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out[-3000:]
    last = out.strip().splitlines()[-1]
    assert last.startswith(f"soak: interrupted (Ctrl-C): {run} keeps its checkpoint of update "), last
    assert last.endswith("; the same command resumes after it"), last
    saved = int(last.split("checkpoint of update ")[1].split("/")[0])
    assert saved >= 3 and load_params(run)[1]["update"] == saved - 1, last  # the 3rd line's save finished too
    assert _lines(run) == saved, (_lines(run), last)
    with open(tmp_path / "resumed.log", "w") as log:
        _run_to_end(run, log)
    want, _ = load_params(tmp_path / "reference")
    have, have_meta = load_params(run)
    assert have_meta["update"] == NUM_UPDATES - 1
    for name in want:
        np.testing.assert_allclose(np.asarray(have[name]), np.asarray(want[name]), rtol=1e-5, atol=1e-7, err_msg=name)
    got = read_metrics(run)
    assert [r["update"] for r in got] == list(range(NUM_UPDATES))
    assert_records_match(read_metrics(tmp_path / "reference"), got, rtol=1e-5, atol=1e-7)
