"""Tests of ridegym.remote (the pyzmq client of `ridegym serve`).

The encoding tests need only msgpack and pyzmq and compare the client's bytes with the
golden fixtures of the Rust test suite (tests/fixtures/protocol). The end-to-end tests start
a server: `$RIDEGYM_SERVER_CMD` (a command to which `--bind ADDR` is appended) or else
`target/{release,debug}/ridegym serve`; they skip when no server binary serves.
"""

from __future__ import annotations

import os
import pathlib
import shlex
import socket
import subprocess
import time

import pytest

np = pytest.importorskip("numpy")
msgpack = pytest.importorskip("msgpack")
zmq = pytest.importorskip("zmq")
pytest.importorskip("gymnasium")
remote = pytest.importorskip("ridegym.remote")

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "protocol"


def fixture(name: str) -> bytes:
    path = FIXTURES / f"{name}.bin"
    if not path.exists():
        pytest.skip(f"fixture {path} not found")
    return path.read_bytes()


# -- encoding, against the Rust golden fixtures ------------------------------------------


def test_ping_request_bytes_match_fixture():
    assert remote.encode_message("ping", 6, {}) == fixture("ping_request")


def test_step_request_bytes_match_fixture():
    body = {"actions": remote.encode_array(np.array([[0.5], [-1.0]]))}
    assert remote.encode_message("step", 4, body) == fixture("step_request")


def test_make_request_bytes_match_fixture():
    body = {
        "env_id": "ridegym/Toy-v0",
        "num_envs": 2,
        "settings": [{"max_steps": 50, "target": 2.5}],
    }
    assert remote.encode_message("make", 2, body) == fixture("make_request")


def test_step_reply_fixture_decodes_to_arrays_with_masks():
    m = remote.decode_message(fixture("step_reply"))
    body = m["body"]
    obs = remote.decode_array(body["obs"])
    assert obs.dtype == np.float32 and obs.shape == (2, 4)
    assert remote.decode_array(body["terminated"]).tolist() == [False, True]
    infos = {k: remote.decode_array(v) for k, v in body["infos"].items()}
    assert infos["_episode_return"].tolist() == [False, True]
    assert infos["episode_return"][1] == np.float32(-3.25)


def test_hello_with_token_request_bytes_match_fixture():
    body = {"client": "ridegym.remote", "token": "0123456789abcdef0123456789abcdef"}
    assert remote.encode_message("hello", 10, body) == fixture("hello_token_request")


def test_set_settings_request_bytes_match_fixture():
    body = {"env_index": 1, "settings": {"max_steps": 20}}
    assert remote.encode_message("set_settings", 11, body) == fixture("set_settings_request")


def test_spaces_fixture_bounds_are_infinite_float32():
    body = remote.decode_message(fixture("spaces_reply"))["body"]
    low = remote.decode_array(body["observation"]["low"])
    assert low.dtype == np.float32 and np.all(np.isneginf(low))


def test_error_class_carries_code():
    e = remote.RemoteError("bad_settings", "k_f out of range")
    assert e.code == "bad_settings" and "k_f" in str(e)
    assert isinstance(remote.RemoteTimeoutError("timeout", "x"), remote.RemoteError)


# -- timeouts without a server ------------------------------------------------------------


def test_silent_server_raises_timeout_instead_of_hanging():
    ctx = zmq.Context.instance()
    router = ctx.socket(zmq.ROUTER)  # accepts, never answers
    port = router.bind_to_random_port("tcp://127.0.0.1")
    try:
        t0 = time.monotonic()
        with pytest.raises(remote.RemoteTimeoutError, match="no reply"):
            remote.RemoteVectorEnv(f"tcp://127.0.0.1:{port}", 2, timeout_s=0.3)
        assert time.monotonic() - t0 < 3.0
    finally:
        router.close(linger=0)


# -- end to end ----------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_command() -> list[str] | None:
    cmd = os.environ.get("RIDEGYM_SERVER_CMD")
    if cmd:
        return shlex.split(cmd)
    for profile in ("release", "debug"):
        exe = ROOT / "target" / profile / "ridegym"
        if exe.exists():
            return [str(exe), "serve"]
    return None


def start_server(token: str | None = None):
    """Starts a server (with ``token`` in RIDEGYM_TOKEN if given); yields (address, env_id)
    once it answers ``ping``, and stops it with SIGTERM, which it must obey promptly."""
    cmd = server_command()
    if cmd is None:
        pytest.skip("no ridegym server binary (build it or set RIDEGYM_SERVER_CMD)")
    address = f"tcp://127.0.0.1:{free_port()}"
    env = {k: v for k, v in os.environ.items() if k != remote.TOKEN_ENV_VAR}
    if token is not None:
        env[remote.TOKEN_ENV_VAR] = token
    proc = subprocess.Popen(
        [*cmd, "--bind", address], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env
    )
    ctx = zmq.Context.instance()
    info = None
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and proc.poll() is None:
        s = ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.connect(address)
        hello = {"client": "pytest"} if token is None else {"client": "pytest", "token": token}
        s.send(remote.encode_message("hello", 1, hello))
        if s.poll(300):
            info = remote.decode_message(s.recv())["body"]
        s.close(linger=0)
        if info is not None:
            break
    if info is None:
        proc.kill()
        pytest.skip(f"{' '.join(cmd)} does not serve (not wired yet?)")
    env_ids = info["env_ids"]
    env_id = "ridegym/Toy-v0" if "ridegym/Toy-v0" in env_ids else env_ids[0]
    yield address, env_id
    proc.terminate()  # SIGTERM: the server must shut down cleanly and promptly
    try:
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.fixture(scope="module")
def server():
    yield from start_server()


TOKEN = "pytest-token-0123456789abcdef"


@pytest.fixture(scope="module")
def token_server():
    yield from start_server(TOKEN)


def rollout(env, seed: int, steps: int):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rng = np.random.default_rng(0)
    for _ in range(steps):
        actions = rng.uniform(-1.2, 1.2, size=env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, infos = env.step(actions)
        out.append((obs, reward, terminated, truncated, sorted(infos)))
    return out


def same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def test_spaces_and_shapes_are_gymnasium_vector(server):
    address, env_id = server
    env = remote.RemoteVectorEnv(address, 4, timeout_s=10, env_id=env_id)
    try:
        assert env.metadata["autoreset_mode"] == remote._NEXT_STEP
        assert env.num_envs == 4
        assert env.single_observation_space.dtype == np.float32
        obs, infos = env.reset(seed=1)
        assert obs.shape == (4, *env.single_observation_space.shape)
        assert isinstance(infos, dict)
        obs, reward, terminated, _truncated, infos = env.step(env.action_space.sample())
        assert reward.shape == (4,) and terminated.dtype == np.bool_
        for key in infos:
            if not key.startswith("_"):
                assert infos[f"_{key}"].shape == (4,)
    finally:
        env.close()


def test_same_seed_gives_bit_identical_trajectories(server):
    address, env_id = server
    a = remote.RemoteVectorEnv(address, 3, timeout_s=10, env_id=env_id)
    b = remote.RemoteVectorEnv(address, 3, timeout_s=10, env_id=env_id)
    try:
        assert same(rollout(a, 11, 30), rollout(b, 11, 30))
    finally:
        a.close()
        b.close()


def test_remote_speed_bumps_match_in_process_make_vec_bit_for_bit(server):
    """The real environment through the server equals gymnasium.make_vec of it, bit for bit:
    observations, rewards, terminations, truncations, and the episode-end mean peak."""
    address, _ = server
    gym = pytest.importorskip("gymnasium")
    import ridegym

    short = dict(n_bumps=2, initial_speed_kmh=45.0, run_out_m=2.0, first_bump_x_m=3.0)
    local = gym.make_vec(
        ridegym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", **short
    )
    far = remote.RemoteVectorEnv(address, 3, timeout_s=60, env_id=ridegym.ENV_ID, **short)
    try:
        a_obs, _ = local.reset(seed=5)
        b_obs, _ = far.reset(seed=5)
        assert same(a_obs, b_obs)
        rng = np.random.default_rng(0)
        ended = 0
        for _ in range(30):
            actions = rng.uniform(-1.0, 1.0, size=(3, 1)).astype(np.float32)
            a = local.step(actions)
            b = far.step(actions)
            for x, y in zip(a[:4], b[:4], strict=True):
                assert same(np.asarray(x), np.asarray(y))
            key = "mean_bump_accel_peak_m_per_s2"
            if key in a[4]:
                ended += 1
                mask = np.asarray(a[4]["_" + key])
                assert same(mask, np.asarray(b[4]["_" + key]))
                assert same(
                    np.asarray(a[4][key][mask], dtype=np.float64),
                    np.asarray(b[4][key][mask], dtype=np.float64),
                )
        assert ended > 0
    finally:
        local.close()
        far.close()


def test_bad_settings_and_misuse_raise_remote_error(server):
    address, env_id = server
    with pytest.raises(remote.RemoteError) as info:
        remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id, no_such_setting=1.0)
    assert info.value.code == "bad_settings"
    with pytest.raises(remote.RemoteError) as info:
        remote.RemoteVectorEnv(address, 0, timeout_s=10, env_id=env_id)
    assert info.value.code == "invalid_argument"
    env = remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id)
    try:
        with pytest.raises(remote.RemoteError) as info:
            env.step(env.action_space.sample())  # before reset
        assert info.value.code == "out_of_order"
        env.reset(seed=0)
        with pytest.raises(remote.RemoteError) as info:
            env.step(np.full(env.action_space.shape, np.nan, dtype=np.float32))
        assert info.value.code == "invalid_argument"
        env.step(env.action_space.sample())  # still usable
    finally:
        env.close()
    with pytest.raises(remote.RemoteError):
        env.step(env.action_space.sample())  # closed


def test_client_killed_mid_episode_does_not_disturb_others(server):
    address, env_id = server
    keeper = remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id)
    try:
        keeper.reset(seed=3)
        victim = remote.RemoteVectorEnv(address, 8, timeout_s=10, env_id=env_id)
        victim.reset(seed=4)
        victim._socket.send(
            remote.encode_message(
                "step", 99, {"actions": remote.encode_array(victim.action_space.sample())}
            )
        )
        victim._drop_socket()  # vanish with a request in flight
        for _ in range(20):
            keeper.step(keeper.action_space.sample())
    finally:
        keeper.close()


# -- stable-baselines3 over the remote env --------------------------------------------------

SB3_SHORT = dict(n_bumps=2, first_bump_x_m=4.0, bump_spacing_m=3.0, run_out_m=1.0, time_limit_s=3.0)


def test_reset_ended_resets_only_ended_envs(server):
    address, env_id = server
    if env_id != "ridegym/Toy-v0":
        pytest.skip("needs the toy env")
    settings = [{"max_steps": 3}, {"max_steps": 50}]
    env = remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id, per_env_settings=settings)
    try:
        with pytest.raises(remote.RemoteError) as info:
            env.reset_ended()  # before reset
        assert info.value.code == "out_of_order"
        env.reset(seed=2)
        for _ in range(3):
            obs, _, _terminated, truncated, _ = env.step(np.zeros((2, 1), np.float32))
        assert truncated.tolist() == [True, False]
        fresh, _ = env.reset_ended()
        assert fresh[1].tobytes() == obs[1].tobytes()  # still running: unchanged
        assert fresh[0][3] == 0.0 and fresh[0].tobytes() != obs[0].tobytes()  # step counter 0
        nxt, reward, _, _, _ = env.step(np.ones((2, 1), np.float32))
        assert reward[0] != 0.0 and nxt[0][3] == np.float32(1 / 3)  # stepped, not reset again
    finally:
        env.close()


def test_sb3_vecenv_over_remote_equals_native_bit_for_bit(server):
    """sb3.VecEnv over RemoteVectorEnv vs over the in-process env: same seed and actions give
    identical obs, rewards, dones and SB3 infos through several episode ends."""
    address, _ = server
    pytest.importorskip("stable_baselines3")
    import ridegym
    import ridegym.sb3

    n = 3
    per_env = [None, {"time_limit_s": 1.0}, {"time_limit_s": 2.0}]
    local = ridegym.sb3.VecEnv(n, env_id=ridegym.ENV_ID, per_env_settings=per_env, **SB3_SHORT)
    far = ridegym.sb3.VecEnv.from_remote(
        address,
        n,
        timeout_s=60,
        env_id=ridegym.ENV_ID,
        per_env_settings=[{**SB3_SHORT, **(p or {})} for p in per_env],
    )
    try:
        local.seed(9)
        far.seed(9)
        assert same(local.reset(), far.reset())
        rng = np.random.default_rng(1)
        ends = 0
        for t in range(150):
            actions = rng.uniform(-1.0, 1.0, size=(n, 1)).astype(np.float32)
            local.step_async(actions)
            far.step_async(actions)
            a_obs, a_rew, a_done, a_inf = local.step_wait()
            b_obs, b_rew, b_done, b_inf = far.step_wait()
            assert same(a_obs, b_obs), t
            assert same(a_rew, b_rew), t
            assert same(a_done, b_done), t
            for i in np.flatnonzero(a_done):
                ends += 1
                x, y = a_inf[i], b_inf[i]
                assert same(x["terminal_observation"], y["terminal_observation"])
                assert x["TimeLimit.truncated"] == y["TimeLimit.truncated"]
                assert x["episode"]["r"] == y["episode"]["r"]
                assert x["episode"]["l"] == y["episode"]["l"]
                assert x["mean_bump_accel_peak_m_per_s2"] == y["mean_bump_accel_peak_m_per_s2"]
        assert ends >= 2, f"only {ends} episode ends"
        assert far.get_attr("render_mode") == [None] * n
    finally:
        local.close()
        far.close()


def test_short_ppo_learn_over_remote_env_completes(server):
    address, _ = server
    sb3 = pytest.importorskip("stable_baselines3")
    import ridegym
    import ridegym.sb3

    env = ridegym.sb3.VecEnv.from_remote(
        address, 2, timeout_s=60, env_id=ridegym.ENV_ID, seed=0, **SB3_SHORT
    )
    try:
        model = sb3.PPO(
            "MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu", verbose=0
        )
        model.learn(total_timesteps=256)
        assert model.num_timesteps >= 256
        action, _ = model.predict(env.reset(), deterministic=True)
        assert action.shape == (2, 1)
    finally:
        env.close()


# -- authentication and remote per-env settings ---------------------------------------------


def test_token_server_refuses_clients_without_the_token_and_serves_those_with_it(
    token_server, monkeypatch
):
    address, env_id = token_server
    monkeypatch.delenv(remote.TOKEN_ENV_VAR, raising=False)
    with pytest.raises(remote.RemoteError) as info:
        remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id)
    assert info.value.code == "unauthorized"
    with pytest.raises(remote.RemoteError) as info:
        remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id, token=TOKEN + "x")
    assert info.value.code == "unauthorized"
    env = remote.RemoteVectorEnv(address, 2, timeout_s=10, env_id=env_id, token=TOKEN)
    try:
        env.reset(seed=0)
        env.step(env.action_space.sample())
    finally:
        env.close()
    monkeypatch.setenv(remote.TOKEN_ENV_VAR, TOKEN)  # the client reads it too
    env = remote.RemoteVectorEnv(address, 1, timeout_s=10, env_id=env_id)
    env.close()


def test_sb3_set_attr_over_remote_equals_native_bit_for_bit(server):
    """set_attr of a settings field on a remote sb3.VecEnv (the server's set_settings) does
    what it does in process: same seed, actions and set_attr give identical trajectories."""
    address, _ = server
    pytest.importorskip("stable_baselines3")
    import ridegym
    import ridegym.sb3

    n = 2
    local = ridegym.sb3.VecEnv(n, env_id=ridegym.ENV_ID, **SB3_SHORT)
    far = ridegym.sb3.VecEnv.from_remote(
        address, n, timeout_s=60, env_id=ridegym.ENV_ID, **SB3_SHORT
    )
    try:
        local.seed(4)
        far.seed(4)
        assert same(local.reset(), far.reset())
        for venv in (local, far):
            venv.set_attr("time_limit_s", 1.0, indices=[1])
        with pytest.raises(remote.RemoteError) as info:
            far.set_attr("time_limit_s", -1.0, indices=[0])  # refused, nothing changes
        assert info.value.code == "bad_settings" and "time_limit_s" in info.value.message
        rng = np.random.default_rng(2)
        lengths = []
        for t in range(200):
            actions = rng.uniform(-1.0, 1.0, size=(n, 1)).astype(np.float32)
            local.step_async(actions)
            far.step_async(actions)
            a_obs, a_rew, a_done, a_inf = local.step_wait()
            b_obs, b_rew, b_done, b_inf = far.step_wait()
            assert same(a_obs, b_obs), t
            assert same(a_rew, b_rew), t
            assert same(a_done, b_done), t
            # Every step's raw state (protocol 1.3), the final one where an episode ended.
            for i in range(n):
                for key in ridegym.STEP_INFO_FIELDS:
                    assert a_inf[i][key] == b_inf[i][key], (t, i, key)
            for i in np.flatnonzero(a_done):
                assert a_inf[i]["episode"]["l"] == b_inf[i]["episode"]["l"]
                assert a_inf[i]["TimeLimit.truncated"] == b_inf[i]["TimeLimit.truncated"]
                lengths.append((i, b_inf[i]["episode"]["l"], b_inf[i]["TimeLimit.truncated"]))
        # From its second episode on, env 1 is truncated at 1 s: 10 control steps of 0.1 s
        # (its first episode, and env 0's, run under the 3 s limit of SB3_SHORT).
        env_1 = [(length, trunc) for i, length, trunc in lengths if i == 1]
        assert len(env_1) >= 3 and env_1[0][0] > 10, lengths
        assert all(e == (10, True) for e in env_1[1:]), lengths
    finally:
        local.close()
        far.close()
