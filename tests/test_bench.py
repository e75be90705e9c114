"""The benchmark CLI on CPU: bad flags fail clearly; a small run writes figures, ratios and targets."""

import json

import pytest

from train.bench.results import Results
from train.cli import bench


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--parts", "physics,warp_speed"], "choose from"),
        (["--worlds", "16,zero"], "comma-separated integers"),
        (["--batch-sizes", "0"], "positive integers"),
        (["--policies", "gpt"], "choose from"),
    ],
)
def test_bad_flags_fail_with_clear_errors(argv, message, capsys):
    with pytest.raises(SystemExit):
        bench.parse_args(argv)
    assert message in capsys.readouterr().err


def test_small_cpu_run_writes_figures_and_combines(tmp_path):
    status = bench.main(
        [
            "--parts",
            "matmul,baseline,policy",
            "--no-baseline-render",
            "--policies",
            "tiny",
            "--batch-sizes",
            "2",
            "--out",
            str(tmp_path),
            "--tag",
            "t",
        ]
    )
    assert status == 0
    (result,) = tmp_path.glob("*-t.json")
    payload = json.loads(result.read_text())
    rows = {(r["part"], r["name"]): r for r in payload["results"]}
    assert rows[("matmul", "bf16 1024^3 matmul")]["value"] > 0
    assert rows[("baseline", "sequential physics steps/s")]["value"] > 0
    policy = rows[("policy", "tiny forward samples/s @batch 2")]
    assert policy["value"] > 0 and 0 < policy["mfu"] < 1
    assert "## Targets" in result.with_suffix(".md").read_text()

    bench.main(["--combine", str(result), "--out", str(tmp_path / "combined"), "--tag", "c"])
    (combined,) = (tmp_path / "combined").glob("*-c.json")
    assert {r["name"] for r in json.loads(combined.read_text())["results"]} == {r["name"] for r in payload["results"]}


def test_devices_beyond_the_local_count_fail_clearly(capsys):
    with pytest.raises(SystemExit, match="sees 4 device"):
        bench.main(["--parts", "iteration", "--devices", "1,8"])


def test_scaling_efficiency_compares_per_device_rates(tmp_path):
    res = Results(tmp_path, "cpu", "s")
    for devices, rate in ((1, 1000.0), (2, 1900.0), (8, 7200.0)):
        res.add(
            "iteration",
            f"small PPO iteration @128px, {64 * devices} worlds on {devices} device(s)",
            rate,
            "control steps/s",
            policy="small",
            image_size=128,
            worlds=64 * devices,
            devices=devices,
            worlds_per_device=64,
        )
    res.add(
        "iteration",
        "small PPO iteration @128px, 128 worlds on 2 device(s), other size",
        5000.0,
        "control steps/s",
        policy="small",
        image_size=128,
        devices=2,
        worlds_per_device=128,
    )
    res.finalize()
    efficiency = {r["devices"]: r.get("scaling_efficiency") for r in res.rows if r.get("worlds_per_device") == 64}
    assert efficiency == {1: 1.0, 2: pytest.approx(0.95), 8: pytest.approx(0.9)}
    assert "scaling_efficiency" not in res.rows[-1]  # no 1-device run at 128 worlds per device
    targets = {t["target"]: t for t in res.targets}
    assert targets["iteration/scaling_efficiency/small@8"]["achieved"] == pytest.approx(0.9)
    assert targets["iteration/control_steps_per_s/small@128"]["achieved"] == 1000.0  # one device only


def test_seed_table_names_the_seed_a_second_stage_started_from(tmp_path):
    """bench/seed_table.py: GRPO runs share their own stage seed (0); the column must name the PPO seed each
    started from (test.json's init_from), or three runs from seeds 0, 7 and 1 read as three of seed 0."""
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).parents[1] / "bench" / "seed_table.py"
    spec = importlib.util.spec_from_file_location("seed_table", path)
    seed_table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(seed_table)
    (tmp_path / "ppo_s7").mkdir()
    (tmp_path / "ppo_s7" / "config.json").write_text(json.dumps({"seed": 7}))
    assert seed_table._init_seed(f"{tmp_path / 'ppo_s7'} update 110") == 7
    assert seed_table._init_seed(f"{tmp_path / 'gone'} update 3") is None and seed_table._init_seed(None) is None


def test_stop_traces_tells_overshoot_from_drift():
    """bench/stop_traces.py: an episode that leaves the radius within the chunk that entered it overshot; one that
    held it into a later decision and then left drifted; one that ends inside stayed. Catches a classification by
    the first exit only (an episode can leave, come back, and leave for good later)."""
    import importlib.util
    import pathlib

    import numpy as np

    path = pathlib.Path(__file__).parents[1] / "bench" / "stop_traces.py"
    spec = importlib.util.spec_from_file_location("stop_traces", path)
    stop_traces = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(stop_traces)
    far, near = 0.2, 0.01
    chunk = 4
    overshoot = [far, far, near, far, far, far, far, far]  # in and out within sub-actions 0-3
    drift = [far, far, far, near, near, far, far, far]  # entered in chunk 0, left in chunk 1
    back_and_drift = [far, near, far, far, near, near, far, far]  # first exit in chunk 0, for good in chunk 1
    stayed = [far, far, far, far, far, near, near, near]
    never = [far] * 8
    counts = stop_traces.classify(np.asarray([overshoot, drift, back_and_drift, stayed, never]), chunk, 0.05)
    assert counts["never_reached"] == 1 and counts["reached_and_ended_inside"] == 1
    assert counts["reached_and_left"] == 3
    assert counts["left_for_good_in_the_entry_chunk (overshoot)"] == 1
    assert counts["left_for_good_in_a_later_decision (drift)"] == 2
    assert counts["first_exit_in_the_entry_chunk"] == 2 and counts["first_exit_in_a_later_decision"] == 1


def test_direction_reach_bins_starts_along_the_axis_and_lists_only_failures():
    """bench/direction_reach.py: the start is measured along the direction's axis (move left: -x, so the starts
    furthest left fill its last quarter); failures come shortest first. Catches the start binned by raw x whatever
    the direction, or successes listed as failures."""
    import importlib.util
    import pathlib

    import numpy as np

    path = pathlib.Path(__file__).parents[1] / "bench" / "direction_reach.py"
    spec = importlib.util.spec_from_file_location("direction_reach", path)
    direction_reach = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(direction_reach)
    x = np.array([-0.16, -0.12, -0.08, -0.04, 0.0, 0.04, 0.08, 0.12])
    reached = np.array([0.10, 0.12, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3])  # the two starting furthest left stop short
    result = {
        "scene": np.arange(8) + 100,
        "start": np.stack([x, np.zeros(8), np.full(8, 0.4)], axis=1),
        "displacement": np.stack([np.zeros(8), reached / 2, reached], axis=1),
        "predicted": np.full((8, 2), 0.1),
        "goal_offset": np.full((8, 2), 0.2),
        "success": reached >= 0.2,
    }
    report = direction_reach.summary(result, np.array([-1.0, 0.0]))
    assert report["episodes"] == 8 and report["success"] == 6
    assert [f["scene"] for f in report["failures"]] == [100, 101]
    assert report["failures"][0]["start_along_m"] == 0.16
    last = report["by_start"][-1]  # the starts furthest along the axis: x = -0.16, -0.12
    assert last["episodes"] == 2 and last["success"] == 0 and last["displacement_m"][-1] == 0.11
    assert sum(row["episodes"] for row in report["by_start"]) == 8
