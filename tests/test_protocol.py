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
    o = Observation(episode=1, robot=0, step=0, x=0, y=0, yaw=0, width=4, height=2, codec="raw",
                    rgb=bytes(24), depth=np.zeros((2, 4), np.uint16).tobytes(), semantic=bytes(8),
                    instance=bytes(16))
    rgb, depth, sem, inst = o.arrays()
    assert rgb.shape == (2, 4, 3) and depth.dtype == np.float32 and inst.dtype == np.uint16
    bad = msgspec.structs.replace(o, rgb=bytes(5))
    with pytest.raises(MalformedMessage):
        bad.arrays()


def test_observation_images_packed_and_unpacked_into_the_same_arrays():
    rng = np.random.default_rng(3)
    h, w = 24, 32
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = np.where(rng.random((h, w)) < 0.2, 0.0, rng.uniform(0.5, 5.0, (h, w))).astype(np.float32)
    sem = rng.integers(0, 40, (h, w), dtype=np.uint8)
    inst = rng.integers(0, 900, (h, w), dtype=np.uint16)
    for codec in ("zstd", "raw"):
        o = decode(encode(Observation.from_arrays(rgb, depth, sem, inst, codec=codec, episode=1, robot=2, step=3,
                                                  x=0.0, y=0.0, yaw=0.0)), Observation)
        r2, d2, s2, i2 = o.arrays()
        assert (r2 == rgb).all() and (s2 == sem).all() and (i2 == inst).all()
        assert d2.dtype == np.float32 and np.abs(d2 - depth).max() <= 0.0005 + 1e-6  # millimetres
        assert ((d2 == 0) == (depth == 0)).all()
        bare = decode(encode(Observation.from_arrays(None, depth, sem, inst, codec=codec, episode=1, robot=2, step=3,
                                                     x=0.0, y=0.0, yaw=0.0)), Observation)
        assert bare.rgb == b""  # an episode without colour sends none
        r3, d3, s3, i3 = bare.arrays()
        assert r3.shape == (h, w, 3) and not r3.any() and (d3 == d2).all() and (s3 == sem).all()
    flat = Observation.from_arrays(np.zeros((240, 320, 3), np.uint8), np.full((240, 320), 2.0, np.float32),
                                   np.zeros((240, 320), np.uint8), np.zeros((240, 320), np.uint16), episode=1,
                                   robot=0, step=0, x=0.0, y=0.0, yaw=0.0)
    assert len(encode(flat)) < 768_000 / 50


def test_a_packed_image_that_lies_about_its_size_is_refused_unpacked():
    import zstandard

    o = Observation.from_arrays(np.zeros((2, 4, 3), np.uint8), np.ones((2, 4), np.float32), np.zeros((2, 4), np.uint8),
                                np.zeros((2, 4), np.uint16), episode=1, robot=0, step=0, x=0.0, y=0.0, yaw=0.0)
    bomb = zstandard.ZstdCompressor().compress(bytes(50_000_000))  # 50 MB behind a few kB
    for bad in (msgspec.structs.replace(o, depth=bomb), msgspec.structs.replace(o, semantic=b"not zstd"),
                msgspec.structs.replace(o, width=10**6)):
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
