"""The episode result, typed: a real result file reads back field by field,
another version or a broken file is refused, and the greedy row is one too."""

import json
from pathlib import Path

import msgspec
import pytest

from camon.tools.result import RESULT_VERSION, EpisodeResult

EPISODES = Path(__file__).parent / "data" / "episodes"


def test_a_result_of_camon_run_reads_back_typed_and_writes_the_same():
    path = EPISODES / "camon-3r-seed0.json"
    raw = json.loads(path.read_text())
    r = EpisodeResult.load(path)
    assert r.version == RESULT_VERSION and r.goals == raw["goals"] and r.metrics == raw["metrics"]
    assert r.comm.messages == raw["comm"]["messages"] and r.comm.ask_log[0].outcome == raw["comm"]["ask_log"][0][2]
    assert r.leaders[0].why == "bootstrap" and r.agents[1].found_rounds == raw["agents"][1]["found_rounds"]
    assert r.invariants is not None and r.invariants.split_brain_epochs == 0
    again = json.loads(r.to_json())
    again.pop("version")
    raw.pop("version", None)  # the recorded files of before results had versions have none
    assert again == raw  # nothing lost, nothing added but the version


def test_another_version_or_a_broken_file_is_refused(tmp_path):
    raw = json.loads((EPISODES / "camon-3r-seed0.json").read_text())
    (tmp_path / "v9.json").write_text(json.dumps({**raw, "version": 9}))
    with pytest.raises(msgspec.ValidationError, match="version 9"):
        EpisodeResult.load(tmp_path / "v9.json")
    (tmp_path / "bad.json").write_text(json.dumps({**raw, "metrics": {"success": "yes"}}))
    with pytest.raises(msgspec.ValidationError, match="metrics"):
        EpisodeResult.load(tmp_path / "bad.json")
    with pytest.raises(ValueError):
        EpisodeResult.from_dict({"error": "the simulator died", "organization": "camon"})


def test_forged_claims_and_two_leaders_by_hand():
    """Hand-built histories for the invariants that read the wire and the
    robots' telemetry (camon.tools.report)."""
    from camon.protocol import Claim
    from camon.tools.report import forged_claims, two_leaders

    claims = [Claim(holder=0, epoch=3, why="bootstrap"), Claim(holder=1, epoch=4),
              Claim(holder=1, epoch=1000),  # forged in robot 1's name ...
              Claim(holder=1, epoch=1003, why="refute"),  # ... and refuted by it
              Claim(holder=9, epoch=9)]  # a robot the team of 3 does not have
    assert forged_claims(claims, 3) == {(1000, 1), (9, 9)}
    assert forged_claims(claims[:2], 3) == set()
    # Robot 0 leads at 3, hands over to 1 (epoch 4): one stale report in the
    # round of the handoff is no second leader; two in a row are.
    handoff = [(1.0, 0, 3), (2.0, 1, 4), (3.0, 0, None), (4.0, 1, 4)]
    assert two_leaders(handoff) == 0
    assert two_leaders([(1.0, 0, 3), (2.0, 1, 4), (3.0, 0, 3), (4.0, 1, 4)]) == 0  # stale once
    split = [(1.0, 0, 3), (2.0, 1, 4), (3.0, 0, 3), (4.0, 1, 4), (5.0, 0, 3), (6.0, 0, 3)]
    assert two_leaders(split) == 2
    assert two_leaders([(1.0, 0, 6), (2.0, 1, 6), (3.0, 1, 6)]) == 1  # one epoch, two holders
    assert two_leaders([(1.0, 0, 3), (2.0, 1, 4), (3.0, 2, 8), (4.0, 0, 9), (5.0, 0, 9)]) == 0  # always ahead
