"""Validation faults: chunks with non-real dtypes or per-step rotations of 2 pi are refused,
NaN / inf / negative stamps are counted as ``bad_stamp`` without an exception, and non-finite or extreme values never become a chunk:
the policy server answers an error (real websocket server and clients, in-process), the
observation schema refuses states beyond its documented bound, and the policy node's
inference worker refuses non-finite or complex actions from a local or a remote backend."""
from __future__ import annotations

import threading
import warnings

import numpy as np
import pytest
import websockets

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.synthetic import HOME
from hermite_vla_ros.executor.validate import check_chunk, check_timing
from hermite_vla_ros.policy.inference import InferenceRequest, InferenceWorker
from openpi_style_client import OpenpiStyleClient, OpenpiStyleServer, packb
from policy_server.server.client import WebsocketClientPolicy
from policy_server.server.config import ClientConfig, ServerConfig
from policy_server.server.errors import SchemaError
from policy_server.server.schema import check_observation
from policy_server.server.server import ServerThread
from test_server_helpers import TinyTorchPolicy, make_obs
from vla_contracts.chunk_spec import ChunkSpec

pytestmark = pytest.mark.timeout(60)

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=30.0)
DT = SPEC.dt
CFG = ExecutorConfig(blend="ruckig")
MAX_ABS = 1e6  # the observation schema's documented bound on |value|


def _good() -> np.ndarray:
    c = np.zeros((SPEC.T, 7))
    c[:, 0] = 0.001
    return c


def _running() -> ChunkExecutor:
    e = ChunkExecutor(SPEC, CFG)
    e.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    e.start(0.0)
    for i in range(1, 4):
        e.tick(i * DT)
    return e


# -- chunk dtypes -------------------------------------------------------------------------
def _dtype_cases() -> list[tuple[str, object, str]]:
    cplx = _good().astype(complex)
    cplx[2, 3] += 0.5j
    return [("complex", cplx, "complex"),
            ("complex, zero imaginary part", _good().astype(np.complex64), "complex"),
            ("object", _good().astype(object), "object"),
            ("bool", np.zeros((SPEC.T, 7), bool), "bool"),
            ("strings", np.full((SPEC.T, 7), "0.0"), "<U3"),
            ("list of complex", [[0j] * 7] * SPEC.T, "complex")]


@pytest.mark.parametrize("name,chunk,dtype", _dtype_cases(), ids=[c[0] for c in _dtype_cases()])
def test_non_real_dtypes_refused_before_conversion(name, chunk, dtype):
    with warnings.catch_warnings(record=True) as log:
        warnings.simplefilter("always", np.exceptions.ComplexWarning)
        reason, detail = check_chunk(chunk, SPEC, CFG)
    assert reason == "bad_shape", (name, detail)
    assert dtype in detail and "allowed: real float or integer" in detail, detail
    assert not [w for w in log if w.category is np.exceptions.ComplexWarning], "the chunk was converted (imaginary part dropped) before its dtype was checked"


def test_real_dtypes_still_accepted():
    for chunk in (_good(), _good().astype(np.float32), np.zeros((SPEC.T, 7), np.int64),
                  _good().tolist()):
        assert check_chunk(chunk, SPEC, CFG) == ("", "")


def test_complex_chunk_rejected_by_executor_and_nothing_runs():
    e = _running()
    c = _good().astype(complex)
    c[:, 0] += 0.01j
    res = e.submit(c, 3 * DT, 3 * DT)
    assert not res.accepted and res.reason == "bad_shape" and "complex" in res.detail
    assert e.stats.rejections["bad_shape"] == 1 and e.stats.chunks_accepted == 0


# -- rotations that wrap around -------------------------------------------------------------
@pytest.mark.parametrize("axis", [3, 4, 5])
@pytest.mark.parametrize("angle", [2 * np.pi, 2 * np.pi + 0.05, -2 * np.pi, 4 * np.pi])
def test_step_rotation_of_multiples_of_two_pi_refused(axis, angle):
    c = _good()
    c[6, axis] = angle
    reason, detail = check_chunk(c, SPEC, CFG)
    assert reason == "delta_too_large", detail
    assert "step 6" in detail and "'arm'" in detail and "max_step_rotation_rad = 0.1" in detail
    assert f"{abs(angle):.4g}" in detail  # names the value


def test_euler_pi_pi_pi_identity_refused():
    """(pi, pi, pi) in xyz Euler angles is the identity rotation: still a wild step."""
    c = _good()
    c[0, 3:6] = np.pi
    assert check_chunk(c, SPEC, CFG)[0] == "delta_too_large"


def test_small_rotations_still_accepted():
    c = _good()
    c[:, 3:6] = [0.05, -0.05, 0.05]  # geodesic ~0.087 rad, every component 0.05
    assert check_chunk(c, SPEC, CFG) == ("", "")
    c[:, 5] = 0.0999
    c[:, 3:5] = 0.0
    assert check_chunk(c, SPEC, CFG) == ("", "")


# -- stamps -------------------------------------------------------------------------------
@pytest.mark.parametrize("stamp", [np.nan, np.inf, -np.inf, -0.01, -1e9])
def test_bad_stamp_counted_without_exception(stamp):
    e = _running()
    res = e.submit(_good(), stamp, 3 * DT)
    assert not res.accepted and res.reason == "bad_stamp", res
    assert "stamp" in res.detail and "finite" in res.detail and ">= 0" in res.detail
    assert e.stats.rejections["bad_stamp"] == 1 and e.stats.chunks_accepted == 0
    cmd = e.tick(4 * DT)  # the executor keeps working
    assert cmd.chunk_seq == 0 and np.all(np.isfinite(cmd.targets["arm"].pose.position))
    assert e.submit(_good(), 4 * DT, 4 * DT).accepted


@pytest.mark.parametrize("now", [np.nan, np.inf, -np.inf])
def test_non_finite_now_is_bad_stamp(now):
    reason, detail, skipped = check_timing(0.1, now, SPEC, CFG, None, None)
    assert reason == "bad_stamp" and "now" in detail and skipped == 0


def test_bad_stamp_is_the_first_timing_check():
    # a NaN stamp with a chunk in use and one waiting: still bad_stamp, not a comparison
    assert check_timing(np.nan, 1.0, SPEC, CFG, 0.5, 0.6)[0] == "bad_stamp"
    assert check_timing(-0.5, 1.0, SPEC, CFG, 0.5, 0.6)[0] == "bad_stamp"  # not "stale"


# -- the policy server ----------------------------------------------------------------------
class NaNPolicy(TinyTorchPolicy):
    """The tiny policy, except that prompts starting with ``nan`` / ``inf`` give a chunk with
    a non-finite value at [3, 2] (as an overflowing network would)."""

    def infer_batch(self, observations):
        out = super().infer_batch(observations)
        for obs, res in zip(observations, out):
            if obs["prompt"] in ("nan", "inf"):
                res["actions"] = res["actions"].copy()
                res["actions"][3, 2] = float(obs["prompt"])
        return out


def _refusal(client: OpenpiStyleClient, obs: dict) -> tuple[str, int]:
    reply = client.send_raw(packb(obs))
    assert isinstance(reply, str), f"expected an error reply, got a chunk: {reply!r:.200}"
    with pytest.raises(websockets.ConnectionClosed) as info:
        client.ws.recv(timeout=5)
    return reply, info.value.rcvd.code


@pytest.mark.parametrize("max_batch", [1, 4])
def test_server_refuses_non_finite_actions_and_keeps_serving(max_batch):
    policy = NaNPolicy()
    with ServerThread(policy, ServerConfig(port=0, max_batch=max_batch)) as srv:
        keeper = OpenpiStyleClient(srv.url)
        good = make_obs(policy, 1)
        expected = policy.infer(good)["actions"]
        for bad in ("nan", "inf"):
            reply, code = _refusal(OpenpiStyleClient(srv.url), dict(good, prompt=bad))
            assert "inference failed" in reply and "NonFiniteActions" in reply, reply
            assert code == 1011
            np.testing.assert_array_equal(keeper.infer(good)["actions"], expected)
        assert srv.server.refusals == 2
        # our own client raises with the server's reason
        with WebsocketClientPolicy(ClientConfig(url=srv.url, connect_retries=0)) as client:
            with pytest.raises(Exception, match="NonFiniteActions"):
                client.infer(dict(good, prompt="nan"))
        keeper.close()


@pytest.mark.parametrize("value", [1e30, -1e30, 1e7, np.float32(3e38)])
def test_server_refuses_extreme_state_naming_key_and_bound(value):
    policy = TinyTorchPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        obs = make_obs(policy, 2)
        obs["state"][5] = value
        reply, code = _refusal(OpenpiStyleClient(srv.url), obs)
        assert reply.startswith("bad observation") and "'state'" in reply, reply
        assert "1e+06" in reply and code == 1011, reply
        assert policy.batch_sizes == []  # the policy never saw it


def test_schema_bound_is_documented_and_inclusive():
    spec = {"state": {"shape": [3], "dtype": "float32"}}
    from policy_server.server.schema import MAX_ABS_VALUE
    assert MAX_ABS_VALUE == MAX_ABS
    check_observation({"state": np.array([MAX_ABS_VALUE, -MAX_ABS_VALUE, 0], np.float32)}, spec)
    with pytest.raises(SchemaError, match=r"'state'.*state\[1\].*1e\+06"):
        check_observation({"state": np.array([0, 2e6, 0], np.float32)}, spec)
    # with NaN allowed by configuration the bound still applies to the finite values
    check_observation({"state": np.array([np.nan, 1, 0], np.float32)}, spec,
                      reject_nonfinite=False)
    ints = {"state": {"shape": [2], "dtype": "int64"}}
    with pytest.raises(SchemaError, match="'state'"):
        check_observation({"state": np.array([0, 10**12])}, ints)


# -- the policy node's inference worker -------------------------------------------------------
class Recorder:
    def __init__(self) -> None:
        self.results, self.errors = [], []
        self.done = threading.Semaphore(0)

    def on_result(self, res) -> None:
        self.results.append(res)
        self.done.release()

    def on_error(self, req, exc) -> None:
        self.errors.append(exc)
        self.done.release()


def _worker_round(policy, prompts: list[str]) -> tuple[InferenceWorker, Recorder]:
    rec = Recorder()
    worker = InferenceWorker(policy, (10, 7), rec.on_result, rec.on_error)
    try:
        for i, prompt in enumerate(prompts):
            obs = dict(make_obs(TinyTorchPolicy(), i), prompt=prompt)
            worker.submit(InferenceRequest(obs, float(i), 0.0))
            assert rec.done.acquire(timeout=20), "the worker never answered"
    finally:
        worker.close()
    return worker, rec


class ComplexPolicy(TinyTorchPolicy):
    def infer_batch(self, observations):
        out = super().infer_batch(observations)
        for obs, res in zip(observations, out):
            if obs["prompt"] == "complex":
                res["actions"] = res["actions"] + 0.5j
        return out


def test_worker_refuses_non_finite_actions_from_a_local_policy():
    worker, rec = _worker_round(NaNPolicy(), ["nan", "ok", "inf"])
    assert len(rec.results) == 1 and np.isfinite(rec.results[0].actions).all()
    assert len(rec.errors) == 2 and worker.bad_actions == 2 and worker.failed == 2
    assert all("non-finite" in str(e) and "[3, 2]" in str(e) for e in rec.errors), rec.errors


def test_worker_refuses_complex_actions():
    with warnings.catch_warnings(record=True) as log:
        warnings.simplefilter("always", np.exceptions.ComplexWarning)
        worker, rec = _worker_round(ComplexPolicy(), ["complex"])
    assert rec.results == [] and worker.bad_actions == 1, rec.results
    assert "complex" in str(rec.errors[0])
    assert not [w for w in log if w.category is np.exceptions.ComplexWarning]


def test_worker_refuses_non_finite_actions_from_a_remote_server():
    """A plain openpi server (no checks of its own) answering NaN: the remote backend's
    chunk is refused by the worker just the same."""
    policy = TinyTorchPolicy()

    def infer(obs):
        actions = policy.infer(obs)["actions"].copy()
        actions[0, 0] = np.nan
        return {"actions": actions}

    server = OpenpiStyleServer(infer, {"action_spec": {"T": 10, "D": 7}})
    with server:
        remote = WebsocketClientPolicy(ClientConfig(url=f"ws://127.0.0.1:{server.port}",
                                                    connect_retries=0))
        try:
            worker, rec = _worker_round(remote, ["pick"])
        finally:
            remote.close()
    assert rec.results == [] and worker.bad_actions == 1
    assert "non-finite" in str(rec.errors[0]) and "[0, 0]" in str(rec.errors[0])


# -- the policy node (real rclpy) -----------------------------------------------------------
class OverflowingPolicy:
    """A real LocalPolicy whose chunks turn NaN while ``broken`` is set (a network that
    overflows on a wild input), as the node sees it through the Policy protocol."""

    def __init__(self, inner) -> None:
        self.inner, self.broken = inner, True

    @property
    def metadata(self):
        return self.inner.metadata

    def infer(self, obs):
        out = self.inner.infer(obs)
        if self.broken:
            out = dict(out, actions=np.full_like(out["actions"], np.nan))
        return out

    def reset(self):
        self.inner.reset()


def test_policy_node_publishes_no_non_finite_chunk_and_reports_it(ros, tmp_path):
    from diagnostic_msgs.msg import DiagnosticStatus
    from std_msgs.msg import Header

    from hermite_vla_ros.messages import msg_to_chunk, to_stamp
    from hermite_vla_ros.policy.backend import untrained_checkpoint
    from policy_server.local_policy import LocalPolicy
    from ros_fixtures import wait_for
    from test_policy_node import CFG as NODE_CFG, Harness, diag_values

    checkpoint = untrained_checkpoint(NODE_CFG, tmp_path)
    policy = OverflowingPolicy(LocalPolicy.from_checkpoint(checkpoint, warmup=False))
    h = Harness(ros, checkpoint, policy=policy)
    stamp = h.now()
    h.publish_observation(stamp)
    wait_for(lambda: h.observed(stamp), what="the observation at policy_node")
    h.request.publish(Header(stamp=to_stamp(h.now())))
    err = wait_for(lambda: next((d.status[0] for d in h.diags
                                 if d.status[0].level == DiagnosticStatus.ERROR), None),
                   what="an error on /diagnostics")
    assert "NonFiniteActionsError" in err.message and "non-finite" in err.message, err.message
    assert diag_values(next(d for d in h.diags if d.status[0] is err))["bad_actions"] == "1"
    assert h.chunks == [] and h.node.published == 0 and h.node.worker.bad_actions == 1
    policy.broken = False  # the next chunk is fine and is published
    h.request.publish(Header(stamp=to_stamp(h.now())))
    wait_for(lambda: h.chunks, what="a chunk once the policy is finite again")
    chunk, _ = msg_to_chunk(h.chunks[0], NODE_CFG.chunk)
    assert np.isfinite(chunk).all() and len(h.chunks) == 1 and h.node.worker.bad_actions == 1
