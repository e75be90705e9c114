"""`make train` on a CPU: the first stage's test table beside the second stage's training (train.cli.train)."""

import pytest

from train.cli.train import two_stages_beside


class Beside:
    def __init__(self, calls, code):
        self.calls, self.code = calls, code

    def wait(self):
        self.calls.append("wait")
        return self.code

    def terminate(self):
        self.calls.append("terminate")


def _run(first_has_table=False, code=0):
    calls = []

    def train(index, final_eval):
        calls.append((index, final_eval))

    def start():
        calls.append("start")
        return Beside(calls, code)

    two_stages_beside(train, start, first_has_table)
    return calls


def test_the_first_table_runs_beside_the_second_stage_and_before_its_table():
    """Bug: make train ran the first stage's test table, then trained the second stage (the CPU's second core idle
    under the one-core physics); and the second stage's table must come after the first's (it takes its
    baselines)."""
    assert _run() == [(0, False), "start", (1, False), "wait", (1, True)]


def test_a_finished_first_stage_keeps_its_table_and_starts_nothing():
    assert _run(first_has_table=True) == [(0, True), (1, False), (1, True)]


def test_a_failed_table_beside_is_made_in_this_process():
    """Bug: a table process that died left the first stage without a table and Table 1 without its column."""
    assert _run(code=1) == [(0, False), "start", (1, False), "wait", (0, True), (1, True)]


def test_a_stop_during_the_second_stage_stops_the_table_beside():
    """Bug: Ctrl-C (or an error) in the second stage left the table process running after make train ended."""
    calls = []

    def train(index, final_eval):
        calls.append((index, final_eval))
        if index == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        two_stages_beside(train, lambda: Beside(calls, 0), False)
    assert calls == [(0, False), (1, False), "terminate", "wait"]


def test_progress_bars_only_on_a_terminal():
    """Bug: `make train > make_train.log` filled the log with tqdm's carriage-returned bars instead of one line
    per update with the time left."""
    import io
    from types import SimpleNamespace

    from train.run.loop import progress_bars

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    on, off = SimpleNamespace(log=SimpleNamespace(progress=True)), SimpleNamespace(log=SimpleNamespace(progress=False))
    assert progress_bars(on, Terminal()) and not progress_bars(on, io.StringIO())
    assert not progress_bars(off, Terminal())


def test_no_resume_starts_each_stage_over_once_and_not_again_for_its_table(monkeypatch, tmp_path):
    """Bug: `make train TRAIN_ARGS=--no-resume` trained the second stage, then, calling it again for its test table,
    moved that run aside and trained it all over."""
    import train.cli.train as cli

    calls = []

    def stage(name, cfg, backend, init_from, *, resume, final_eval):
        calls.append((name, resume, final_eval))
        return {"test": None}

    class Beside:
        def __init__(self, *args):
            calls.append("beside")

        def wait(self):
            return 0

    monkeypatch.setattr(cli, "_train_stage", stage)
    monkeypatch.setattr(cli, "_TableBeside", Beside)
    monkeypatch.setattr(cli, "_write_pair", lambda *cfgs: calls.append("pair"))
    monkeypatch.setattr(cli, "check_backend", lambda cpu: "cpu")
    monkeypatch.setattr(cli, "maybe_initialize_distributed", lambda: None)
    monkeypatch.setattr(cli, "default_plan", lambda: ["cpu_pixels_objects", "cpu_pixels_objects_grpo"])
    assert cli.run(cli.parse_args(["--no-resume", "--out", str(tmp_path)])) == 0
    assert calls == [
        ("cpu_pixels_objects", False, False),
        "beside",
        ("cpu_pixels_objects_grpo", False, False),
        ("cpu_pixels_objects_grpo", True, True),
        "pair",
    ]
