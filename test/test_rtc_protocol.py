"""The committed action prefix over the websocket protocol (real server over loopback, real
checkpoint): the prefix round-trips and conditions the served sampler exactly as in-process,
an old-style request without it still works, a malformed one is refused naming the key, and
the schema accepts it beside a strict observation_spec."""
from __future__ import annotations

import numpy as np
import pytest

from policy_server.server.client import WebsocketClientPolicy
from policy_server.server.config import ClientConfig, ServerConfig
from policy_server.server.errors import RemotePolicyError, SchemaError
from policy_server.server.schema import check_observation
from policy_server.server.server import ServerThread
from vla_contracts.action_prefix import PREFIX_KEY, ActionPrefix, supports_rtc
from vla_contracts.chunk_spec import ChunkSpec

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.models.config import ModelConfig

    path = tmp_path_factory.mktemp("ck") / "ch"
    return create_untrained_checkpoint(path, ChunkSpec(T=10, W=5, K=2),
                                       ModelConfig(variant="ch", image_size=(32, 32), d_model=32,
                                                   expert_layers=1, aux_hidden=32,
                                                   text_encoder="hashed"), seed=3)


def test_prefix_round_trips_and_old_requests_still_work(checkpoint):
    from policy_server.local_policy import LocalPolicy

    served = LocalPolicy.from_checkpoint(checkpoint, seed=0)
    reference = LocalPolicy.from_checkpoint(checkpoint, seed=0)
    with ServerThread(served, ServerConfig(port=0)) as srv:  # allow_extra_keys off (strict)
        client = WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env="",
                                                    backoff_s=0.05, backoff_max_s=0.5))
        assert supports_rtc(client.metadata) and client.metadata["rtc"]["key"] == PREFIX_KEY
        obs = reference.dummy_observation()
        old = client.infer(obs)  # an old-style request: no prefix key
        np.testing.assert_array_equal(old["actions"], reference.infer(obs)["actions"])
        assert "rtc" not in old
        y = old["actions"][4:] + np.float32(0.001)
        for mode in ("hard", "guided"):
            prefix = ActionPrefix(y, 3, mode)
            got = client.infer(dict(obs, **{PREFIX_KEY: prefix.to_wire()}))
            expected = reference.infer(obs, prefix)
            np.testing.assert_array_equal(got["actions"], expected["actions"])
            assert got["rtc"] == {"mode": mode, "frozen_steps": 3, "length": 6}
            if mode == "hard":
                np.testing.assert_array_equal(got["actions"][:3], y[:3])
        with pytest.raises(RemotePolicyError, match=r"action_prefix.*frozen_steps = 9"):
            client.infer(dict(obs, **{PREFIX_KEY: {"actions": y, "frozen_steps": 9}}))
        after = client.infer(obs)  # the connection survives a refusal
        np.testing.assert_array_equal(after["actions"], reference.infer(obs)["actions"])
        client.close()


def test_schema_accepts_the_prefix_beside_a_strict_spec_and_nothing_else():
    spec = {"state": {"shape": [8], "dtype": "float32"}}
    y = np.zeros((4, 7), np.float32)
    obs = {"state": np.zeros(8, np.float32),
           PREFIX_KEY: {"actions": y, "frozen_steps": 2, "mode": "hard"}}
    out = check_observation(obs, spec)
    assert isinstance(out[PREFIX_KEY], ActionPrefix) and out[PREFIX_KEY].frozen_steps == 2
    with pytest.raises(SchemaError, match="'other' is not expected"):
        check_observation(dict(obs, other=1), spec)
    with pytest.raises(SchemaError, match=r"action_prefix.*mode = 'x'"):
        check_observation(dict(obs, **{PREFIX_KEY: {"actions": y, "frozen_steps": 1,
                                                    "mode": "x"}}), spec)
