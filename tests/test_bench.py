"""The benchmark CLI on CPU: bad flags fail clearly; a small run writes figures, ratios and targets."""
import json

import pytest

from train import bench


@pytest.mark.parametrize("argv, message", [
    (["--parts", "physics,warp_speed"], "choose from"),
    (["--worlds", "16,zero"], "comma-separated integers"),
    (["--batch-sizes", "0"], "positive integers"),
    (["--policies", "gpt"], "choose from"),
])
def test_bad_flags_fail_with_clear_errors(argv, message, capsys):
    with pytest.raises(SystemExit):
        bench.parse_args(argv)
    assert message in capsys.readouterr().err


def test_small_cpu_run_writes_figures_and_combines(tmp_path):
    status = bench.main(["--parts", "matmul,baseline,policy", "--no-baseline-render", "--policies", "tiny",
                         "--batch-sizes", "2", "--out", str(tmp_path), "--tag", "t"])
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
