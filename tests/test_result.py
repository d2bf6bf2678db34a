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
