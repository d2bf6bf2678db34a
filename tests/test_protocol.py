import msgspec
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from camon.protocol import Action, EpisodeRequest, Keys, MalformedMessage, Observation, Score, decode, encode


def test_roundtrip_action():
    a = Action(episode=2, robot=1, step=7, action="left")
    assert decode(encode(a), Action) == a


@given(st.binary(max_size=256))
def test_garbage_never_escapes_as_another_error(payload):
    for kind in (Action, EpisodeRequest, Observation, Score):
        try:
            decode(payload, kind)
        except MalformedMessage:
            pass


def test_schema_errors_are_malformed():
    with pytest.raises(MalformedMessage, match="Action"):
        decode(msgspec.msgpack.encode({"episode": 1, "robot": 0, "step": 0, "action": "fly"}), Action)
    with pytest.raises(MalformedMessage):
        decode(msgspec.msgpack.encode({"episode": "x", "robot": 0, "step": 0, "action": "left"}), Action)
    with pytest.raises(MalformedMessage, match="version"):
        decode(msgspec.msgpack.encode({"v": 99, "episode": 1, "robot": 0, "step": 0, "action": "left"}), Action)
    with pytest.raises(MalformedMessage):
        decode(b"", Action)


def test_observation_arrays_checked():
    o = Observation(episode=1, robot=0, step=0, x=0, y=0, yaw=0, width=4, height=2,
                    rgb=bytes(24), depth=np.zeros((2, 4), np.float32).tobytes(), semantic=bytes(8),
                    instance=bytes(16))
    rgb, depth, sem, inst = o.arrays()
    assert rgb.shape == (2, 4, 3) and depth.dtype == np.float32 and inst.dtype == np.uint16
    bad = msgspec.structs.replace(o, rgb=bytes(5))
    with pytest.raises(MalformedMessage):
        bad.arrays()


def test_keys():
    k = Keys("t1")
    assert k.act(3) == "camon/t1/agent/3/act"
    assert Keys.robot_of(k.act(3)) == 3
    assert Keys.robot_of(k.alive_agent(12)) == 12
    assert Keys.robot_of("camon/t1/agent/x/act") is None
    assert Keys.robot_of("camon/t1/sim/score") is None
    for bad in ("", "a/b", "a*", " x"):
        with pytest.raises(ValueError):
            Keys(bad)
