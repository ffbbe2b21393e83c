"""policy_node with ``policy.rtc: guided`` (real rclpy, FastDDS on localhost, a real untrained
LocalPolicy): the first request goes out without a prefix, the next one carries the last
published chunk re-indexed onto the new observation's time grid, with the frozen steps the
latency estimate predicts; a dh policy is refused at start naming the heads that support RTC."""
from __future__ import annotations

import math
import threading
from dataclasses import replace

import numpy as np
import pytest
from std_msgs.msg import Header

from hermite_vla_ros.messages import msg_to_chunk, to_stamp
from hermite_vla_ros.nodes.policy_node import PolicyNode
from hermite_vla_ros.policy.backend import untrained_checkpoint
from policy_server.local_policy import LocalPolicy
from ros_fixtures import wait_for
from test_policy_node import CFG, Harness, diag_values
from vla_contracts.action_prefix import PREFIX_KEY, PrefixError


class RecordingPolicy:
    """A real LocalPolicy that keeps the prefix of every observation it is asked about."""

    def __init__(self, inner) -> None:
        self.inner, self.prefixes = inner, []
        self.lock = threading.Lock()

    @property
    def metadata(self):
        return self.inner.metadata

    def infer(self, obs):
        with self.lock:
            self.prefixes.append(obs.get(PREFIX_KEY))
        return self.inner.infer(obs)

    def reset(self):
        self.inner.reset()


class RtcHarness(Harness):
    def __init__(self, ros, checkpoint, policy):
        import hermite_vla_ros.nodes.policy_node  # noqa: F401 (Harness builds the node)

        orig = ros.make

        def make(cls, cfg, **kw):
            kw["params"] = dict(kw.get("params") or {}, **{"policy.rtc": "guided"})
            return orig(cls, cfg, **kw)

        ros.make = make
        try:
            super().__init__(ros, checkpoint, policy=policy)
        finally:
            ros.make = orig


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return untrained_checkpoint(CFG, tmp_path_factory.mktemp("ckpt"))


def test_node_sends_the_committed_prefix_of_the_expected_length(ros, checkpoint):
    policy = RecordingPolicy(LocalPolicy.from_checkpoint(checkpoint, warmup=False))
    h = RtcHarness(ros, checkpoint, policy)
    assert h.node.rtc is not None and h.node.rtc.mode == "guided"
    dt, T = CFG.chunk.dt, CFG.chunk.T
    s0 = h.now() - 2.0
    h.publish_observation(s0)
    wait_for(lambda: h.observed(s0), what="the first observation at policy_node")
    h.request.publish(Header(stamp=to_stamp(s0)))
    wait_for(lambda: h.chunks, what="the first chunk")
    first, _ = msg_to_chunk(h.chunks[0], CFG.chunk)
    k = 6  # the next observation is 6 steps later
    s1 = s0 + k * dt
    h.publish_observation(s1)
    wait_for(lambda: h.observed(s1), what="the second observation at policy_node")
    r1 = s1 + 0.01
    h.request.publish(Header(stamp=to_stamp(r1)))
    wait_for(lambda: len(h.chunks) >= 2, what="the second chunk")
    assert policy.prefixes[0] is None  # nothing ran before the first chunk
    p = policy.prefixes[1]
    assert p["mode"] == "guided" and p["max_guidance"] == CFG.policy.rtc_max_guidance
    assert p["actions"].shape == (T - k, CFG.chunk.D)
    np.testing.assert_allclose(p["actions"], first[k:], atol=1e-6)
    ex = CFG.executor  # the first latency sample is warm-up: the estimate is the initial one
    assert ex.latency_warmup_samples >= 1
    lead = ex.latency_initial_s + ex.request_margin_s
    assert p["frozen_steps"] == math.ceil((r1 + lead - s1) / dt - 1e-6) > 0
    vals = wait_for(lambda: next((v for v in map(diag_values, h.diags)
                                  if v.get("rtc_prefix_steps") == str(T - k)), None),
                    what="a diagnostic with the prefix length")
    assert vals["rtc_frozen_steps"] == str(p["frozen_steps"])


def test_rtc_with_a_dh_policy_is_refused_at_start(ros, tmp_path):
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.models.config import ModelConfig

    path = create_untrained_checkpoint(tmp_path / "dh", CFG.chunk,
                                       replace(CFG.model, variant="dh", d_model=32,
                                               expert_layers=1, aux_hidden=32, bins=16,
                                               cnn_channels=(8, 16), image_size=(32, 32)),
                                       seed=0)
    assert isinstance(CFG.model, ModelConfig)
    policy = LocalPolicy.from_checkpoint(path, warmup=False)
    with pytest.raises(PrefixError, match=r"\['flow', 'reg', 'ch'\].*'dh'"):
        RtcHarness(ros, path, policy)
