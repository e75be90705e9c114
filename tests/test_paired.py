"""Per-episode outcome files and the paired test of two policies on the same scenes (train/eval/paired.py)."""

import numpy as np
import pytest

from train.eval.paired import EPISODE_COLUMNS, compare, mcnemar_exact, read_episodes, write_episodes
from train.eval.validator import Episodes

INSTRUCTIONS = ("move left", "move to apple", "move to bowl")


def test_mcnemar_exact_matches_the_binomial_tail():
    """Two-sided exact McNemar: p = 2 P(X <= min(b, c)) for X ~ Bin(b + c, 1/2), capped at 1 (reference values
    from the binomial distribution: 2 * (1 + 10 + 45) / 2**10 for 2 against 8)."""
    assert mcnemar_exact(2, 8) == pytest.approx(2 * 56 / 1024)
    assert mcnemar_exact(8, 2) == mcnemar_exact(2, 8)
    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(5, 5) == 1.0
    assert mcnemar_exact(0, 10) == pytest.approx(2 / 1024)


def _episodes(success, final):
    n = len(success)
    fields = {
        "success": np.asarray(success, float),
        "final_success": np.asarray(final, float),
        "success_tight": np.zeros(n),
        "final_tight": np.zeros(n),
        "start_distance": np.full(n, 0.3),
        "closest": np.linspace(0.0, 0.1, n),
        "final_distance": np.linspace(0.01, 0.2, n),
    }
    return Episodes(instruction=np.asarray([0, 1, 2, 1, 2, 1]), fields=fields)


def test_episodes_file_round_trips_and_pairs_by_scene(tmp_path):
    """Catches a pairing that counts direction episodes among the objects' or drops the discordant pairs."""
    write_episodes(tmp_path / "a.csv", _episodes([1, 1, 1, 0, 1, 1], [1, 0, 1, 0, 1, 0]), INSTRUCTIONS)
    write_episodes(tmp_path / "b.csv", _episodes([0, 0, 1, 1, 0, 0], [0, 0, 1, 1, 0, 0]), INSTRUCTIONS)
    a, b = read_episodes(tmp_path / "a.csv"), read_episodes(tmp_path / "b.csv")
    assert list(a["instruction"]) == [INSTRUCTIONS[i] for i in (0, 1, 2, 1, 2, 1)]
    assert a["first_passage"].dtype == bool and a["final_distance_m"][-1] == pytest.approx(0.2)
    first = compare(a, b, "first_passage")
    assert (first["episodes"], first["only_a"], first["only_b"], first["both"]) == (5, 3, 1, 1)
    assert first["difference"] == pytest.approx(100 * (4 / 5 - 2 / 5))
    assert first["mcnemar_p"] == pytest.approx(mcnemar_exact(3, 1))
    end = compare(a, b, "at_end")
    assert (end["only_a"], end["only_b"], end["both"]) == (1, 1, 1)


def test_pairing_refuses_another_protocol_and_a_foreign_file(tmp_path):
    write_episodes(tmp_path / "a.csv", _episodes([1] * 6, [1] * 6), INSTRUCTIONS)
    other = _episodes([1] * 6, [1] * 6)
    other.instruction = np.asarray([0, 2, 1, 1, 2, 1])
    write_episodes(tmp_path / "b.csv", other, INSTRUCTIONS)
    with pytest.raises(ValueError, match="not of the same protocol"):
        compare(read_episodes(tmp_path / "a.csv"), read_episodes(tmp_path / "b.csv"), "at_end")
    (tmp_path / "c.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not an episodes file"):
        read_episodes(tmp_path / "c.csv")
    assert EPISODE_COLUMNS[0] == "scene"
