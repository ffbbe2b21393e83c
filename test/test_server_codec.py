"""Wire codec, observation schema, key map, API-key check and server config (no sockets)."""
from __future__ import annotations

import msgpack
import numpy as np
import pytest

import openpi_style_client as openpi
from hermite_vla_ros.config import ConfigError, from_mapping
from policy_server.server.auth import key_matches
from policy_server.server.codec import CodecError, packb, unpackb
from policy_server.server.keymap import KeyMap
from policy_server.server.schema import (SchemaError, check_observation, example_observation,
                                         validate_spec)

ALLOWED = [np.bool_, np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32,
           np.uint64, np.float16, np.float32, np.float64]

SPEC = {"images": {"scene": {"shape": [4, 5, 3], "dtype": "uint8"},
                   "wrist": {"shape": [4, 5, 3], "dtype": "uint8"}},
        "state": {"shape": [8], "dtype": "float32"},
        "prompt": {"shape": [], "dtype": "str"}}


def _nd(dtype: str, data: bytes = b"\0" * 8, shape=(1,)) -> bytes:
    return msgpack.packb({b"__ndarray__": True, b"data": data, b"dtype": dtype,
                          b"shape": list(shape)})


@pytest.mark.parametrize("dtype", ALLOWED)
def test_roundtrip_every_allowed_dtype_and_openpi_bytes_identical(dtype):
    rng = np.random.default_rng(3)
    arr = (rng.random((3, 2, 4)) * 100).astype(dtype)
    msg = {"a": arr, "empty": np.zeros((0, 3), dtype), "scalar": dtype(7) if dtype is not
           np.bool_ else np.bool_(True), "nested": {"s": "text", "n": [1, 2.5, None]}}
    ours = packb(msg)
    assert ours == openpi.packb(msg)  # byte-identical to openpi's packer
    for decoded in (unpackb(ours), openpi.unpackb(ours)):
        assert decoded["a"].dtype == arr.dtype and decoded["a"].shape == arr.shape
        np.testing.assert_array_equal(decoded["a"], arr)
        assert decoded["empty"].shape == (0, 3)
        assert decoded["scalar"] == msg["scalar"]
        if dtype is not np.float64:  # np.float64 is a Python float: msgpack packs it natively
            assert decoded["scalar"].dtype == arr.dtype
        assert decoded["nested"] == {"s": "text", "n": [1, 2.5, None]}
    assert unpackb(ours)["a"].flags.writeable


def test_non_contiguous_array_roundtrip():
    arr = np.arange(24, dtype=np.float32).reshape(4, 6)[:, ::2]
    np.testing.assert_array_equal(unpackb(packb({"x": arr}))["x"], arr)


@pytest.mark.parametrize("value", [np.zeros(2, np.complex64), np.array([object()]),
                                   np.zeros(2, dtype=[("a", "<f4")]), np.array(["ab"]),
                                   np.complex128(1j), object(), {1, 2}])
def test_encode_refuses_unsupported(value):
    with pytest.raises(CodecError, match="refused|cannot encode"):
        packb({"x": value})


@pytest.mark.parametrize("frame, match", [
    (_nd("|O"), "object"), (_nd("<c8"), "complex"), (_nd("|V8"), "void"),
    (_nd("<f4,<i4"), "void"), (_nd("<U1", shape=(2,)), "text array of shape \\[2\\]"),
    (_nd("|S4", shape=(2,)), "text array of shape \\[2\\]"), (_nd("<U0", b""), "no width"),
    (_nd("<M8[s]"), "datetime"), (_nd("(2,)<f4"), "refused"), (_nd("nonsense"), "not a numpy"),
    (_nd("<f4", b"\0" * 7), "needs 4 bytes, got 7"), (_nd("<f4", shape=(-1,)), "non-negative"),
    (_nd("<f4", shape=(1,) * 40), "at most"), (_nd("<f4", data="text"), "data must be bytes"),
    (msgpack.packb({b"__ndarray__": True, b"data": b""}), "exactly the keys"),
    (msgpack.packb({b"__npgeneric__": True, b"data": [1], b"dtype": "<f4"}), "number or bool"),
    (msgpack.packb({b"__npgeneric__": True, b"data": 1, b"dtype": "|O"}), "object"),
    (msgpack.packb(msgpack.ExtType(1, b"xx")), "extension type"),
    (msgpack.packb({1: 2}), "malformed"), (packb({"a": 1}) + b"\x01", "trailing"),
    (b"", "malformed"), (b"\xc1", "malformed"), (b"\x92\x01", "malformed"),
])
def test_decode_refuses_bad_frames(frame, match):
    with pytest.raises(CodecError, match=match):
        unpackb(frame)


def test_random_bytes_never_crash_the_decoder():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        frame = rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8).tobytes()
        try:
            unpackb(frame)
        except CodecError:
            pass  # refused with our error type; anything else propagates and fails the test


def test_decode_size_limit_and_type():
    with pytest.raises(CodecError, match="exceeds the limit of 10 bytes"):
        unpackb(packb({"a": np.zeros(10)}), max_bytes=10)
    with pytest.raises(CodecError, match="must be bytes"):
        unpackb("text")  # type: ignore[arg-type]


def _good_obs() -> dict:
    return example_observation(SPEC, seed=1)


def test_example_observation_passes_and_covers_spec():
    obs = _good_obs()
    check_observation(obs, SPEC)
    assert obs["images"]["scene"].dtype == np.uint8 and obs["state"].shape == (8,)
    assert isinstance(obs["prompt"], str)


@pytest.mark.parametrize("mutate, match", [
    (lambda o: o["images"].pop("wrist"), "'images/wrist' is missing"),
    (lambda o: o.pop("state"), "'state' is missing"),
    (lambda o: o.__setitem__("extra", 1), "'extra' is not expected"),
    (lambda o: o["images"].__setitem__("top", o["images"]["scene"]), "'images/top' is not"),
    (lambda o: o.__setitem__("state", o["state"].astype(np.float64)),
     "'state': dtype float64, expected float32"),
    (lambda o: o["images"].__setitem__("scene", np.zeros((4, 5), np.uint8)),
     r"'images/scene': shape \[4, 5\], expected \[4, 5, 3\]"),
    (lambda o: o["images"].__setitem__("scene", np.zeros((5, 4, 3), np.uint8)),
     r"'images/scene': shape \[5, 4, 3\]"),
    (lambda o: o.__setitem__("state", np.full(8, np.nan, np.float32)), "'state': contains NaN"),
    (lambda o: o.__setitem__("prompt", 3), "'prompt': expected text, got int"),
    (lambda o: o.__setitem__("images", [1]), "'images': expected a map"),
    (lambda o: o.__setitem__("state", [0.0] * 8), "'state': expected a float32 array"),
])
def test_schema_errors_name_the_key(mutate, match):
    obs = _good_obs()
    mutate(obs)
    with pytest.raises(SchemaError, match=match):
        check_observation(obs, SPEC)


def test_schema_options_and_wildcards():
    obs = _good_obs()
    obs["extra"] = 1
    check_observation(obs, SPEC, allow_extra=True)
    obs = _good_obs()
    obs["state"][0] = np.inf
    check_observation(obs, SPEC, reject_nonfinite=False)
    wild = {"x": {"shape": [None, -1, 3], "dtype": "float32"}}
    check_observation({"x": np.zeros((2, 7, 3), np.float32)}, wild)
    with pytest.raises(SchemaError, match=r"expected \[any, any, 3\]"):
        check_observation({"x": np.zeros((2, 7, 4), np.float32)}, wild)
    with pytest.raises(SchemaError, match="expected a map"):
        check_observation([1, 2], SPEC)


@pytest.mark.parametrize("spec, match", [
    ({}, "non-empty"), ({"a": 3}, "'a'"), ({"a": {"shape": "x", "dtype": "uint8"}}, "shape"),
    ({"a": {"b": {"shape": [1], "dtype": "notatype"}}}, "'a/b'.*dtype"),
])
def test_validate_spec_refuses_malformed(spec, match):
    with pytest.raises(SchemaError, match=match):
        validate_spec(spec)


def test_key_map_renames_without_touching_input():
    obs = _good_obs()
    km = KeyMap.parse(["images/scene=observation/image", "images/wrist=observation/wrist_image",
                       "state=observation/state"])
    out = km.apply(obs)
    assert sorted(out) == ["observation/image", "observation/state", "observation/wrist_image",
                           "prompt"]
    assert out["observation/image"] is obs["images"]["scene"]
    assert sorted(obs["images"]) == ["scene", "wrist"]  # caller's observation untouched
    nested = KeyMap.parse(["images/scene=images.cam_high"]).apply(obs)
    assert sorted(nested["images"]) == ["cam_high", "wrist"]
    assert KeyMap.parse(["images=imgs"]).apply(obs)["imgs"] is obs["images"]
    with pytest.raises(KeyError, match="no key 'images/top'"):
        KeyMap.parse(["images/top=x"]).apply(obs)
    with pytest.raises(ValueError, match="must look like"):
        KeyMap.parse(["images/scene"])


def test_api_key_check():
    assert key_matches("Api-Key s3cret", "s3cret")
    assert key_matches("api-key s3cret", "s3cret")
    for bad in (None, "", "Api-Key", "Api-Key s3cre", "Api-Key s3cretX", "Bearer s3cret",
                "s3cret", "Api-Key S3CRET"):
        assert not key_matches(bad, "s3cret"), bad


def test_server_config_section_validates():
    cfg = from_mapping({"server": {"port": 9001, "max_batch": 4,
                                   "client": {"key_map": ["state=observation/state"]}}})
    assert cfg.server.port == 9001 and cfg.server.host == "127.0.0.1"
    assert cfg.server.client.key_map == ("state=observation/state",)
    for bad, match in [({"max_batch": 0}, "max_batch"), ({"port": 70000}, "port"),
                       ({"max_wait_ms": -1}, "max_wait_ms"), ({"bogus": 1}, "unknown key"),
                       ({"client": {"key_map": ["nope"]}}, "must look like"),
                       ({"client": {"request_timeout_s": 0}}, "request_timeout_s"),
                       ({"max_frame_bytes": 10}, "max_frame_bytes")]:
        with pytest.raises(ConfigError, match=match):
            from_mapping({"server": bad})
