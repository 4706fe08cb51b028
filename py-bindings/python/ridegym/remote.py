"""Remote ridegym vector environments: a gymnasium ``VectorEnv`` served by ``ridegym serve``.

The wire protocol is documented in PROTOCOL.md at the repository root: ZeroMQ (this client
is a DEALER socket), msgpack envelopes ``{protocol_version, kind, request_id, body}`` and
arrays as ``{dtype, shape, data}`` little-endian blobs.

Example::

    from ridegym.remote import RemoteVectorEnv
    env = RemoteVectorEnv("tcp://127.0.0.1:5555", num_envs=64, timeout_s=10.0, k_f=20000.0)
    obs, infos = env.reset(seed=1)
    obs, reward, terminated, truncated, infos = env.step(env.action_space.sample())
    env.close()

A server started with a token (``ridegym serve --token-file``, required with
``--allow-remote``) needs it in the handshake: pass ``token=...`` or set ``RIDEGYM_TOKEN``.
The token authenticates; it does not encrypt (see PROTOCOL.md, section Security).

Every call waits at most ``timeout_s`` seconds for the server and then raises
:class:`RemoteTimeoutError` instead of hanging; refusals by the server raise
:class:`RemoteError` with the server's ``code`` and ``message``.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Mapping, Sequence
from typing import Any

import msgpack
import numpy as np
import zmq
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

# The package's default env id (v1), one definition for local and remote envs.
from . import DEFAULT_ENV_ID

try:  # The package root defines the common error base when the native module is built.
    from . import RideGymError as _ErrorBase
except ImportError:  # pragma: no cover - depends on how the package is installed
    _ErrorBase = RuntimeError  # type: ignore[misc,assignment]

try:
    from gymnasium.vector import AutoresetMode

    _NEXT_STEP: Any = AutoresetMode.NEXT_STEP
except ImportError:  # gymnasium < 1.1 spells the mode as a string
    _NEXT_STEP = "NextStep"

__all__ = [
    "PROTOCOL_VERSION",
    "RemoteError",
    "RemoteTimeoutError",
    "RemoteVectorEnv",
    "decode_array",
    "decode_message",
    "encode_array",
    "encode_message",
]

PROTOCOL_VERSION = (1, 3)
TOKEN_ENV_VAR = "RIDEGYM_TOKEN"

_DTYPES: dict[str, np.dtype[Any]] = {
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
    "bool": np.dtype("bool"),
    "int32": np.dtype("<i4"),
    "int64": np.dtype("<i8"),
    "uint8": np.dtype("u1"),
}
_NAMES = {v: k for k, v in _DTYPES.items()}


class RemoteError(_ErrorBase):
    """The server refused a request, or the connection failed.

    ``code`` is the protocol's error code (``"out_of_order"``, ``"bad_settings"``, ...; see
    PROTOCOL.md) or ``"timeout"`` / ``"protocol"`` for failures seen by the client.
    """

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message


class RemoteTimeoutError(RemoteError):
    """No reply within ``timeout_s``; the connection is closed and the env unusable."""


def encode_array(values: Any, dtype: str = "float32") -> dict[str, Any]:
    """An array as the protocol's ``{dtype, shape, data}`` map (little-endian, C order)."""
    a = np.ascontiguousarray(values, dtype=_DTYPES[dtype])
    return {"dtype": dtype, "shape": list(a.shape), "data": a.tobytes()}


def decode_array(m: Mapping[str, Any]) -> np.ndarray:
    """A protocol array map as a numpy array (a copy, writable)."""
    try:
        dtype = _DTYPES[m["dtype"]]
        shape = tuple(int(d) for d in m["shape"])
        data = m["data"]
    except (KeyError, TypeError) as e:
        raise RemoteError("protocol", f"bad array in reply: {e!r}") from None
    count = int(np.prod(shape, dtype=np.int64)) if shape else 1
    if len(data) != count * dtype.itemsize:
        raise RemoteError("protocol", f"array data has {len(data)} bytes for shape {shape}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def encode_message(kind: str, request_id: int, body: Mapping[str, Any]) -> bytes:
    """One request envelope as msgpack bytes (field order as the server writes them)."""
    return msgpack.packb(
        {
            "protocol_version": list(PROTOCOL_VERSION),
            "kind": kind,
            "request_id": request_id,
            "body": body,
        },
        use_bin_type=True,
    )


def decode_message(data: bytes) -> dict[str, Any]:
    """One envelope from msgpack bytes."""
    try:
        m = msgpack.unpackb(data, raw=False)
    except Exception as e:  # msgpack raises several types for bad input
        raise RemoteError("protocol", f"undecodable reply: {e!r}") from None
    if not isinstance(m, dict) or not {"kind", "request_id", "body"} <= m.keys():
        raise RemoteError("protocol", "reply is not an envelope map")
    return m


def _box(m: Mapping[str, Any]) -> spaces.Box:
    low = decode_array(m["low"]).astype(np.float32)
    high = decode_array(m["high"]).astype(np.float32)
    return spaces.Box(low=low, high=high, shape=tuple(m["shape"]), dtype=np.float32)


def _settings_list(options: Any) -> list[dict[str, Any]] | None:
    if options is None:
        return None
    if isinstance(options, Mapping):
        return [dict(options)]
    return [dict(o) for o in options]


class RemoteVectorEnv(VectorEnv):
    """``num_envs`` sub-environments stepped by a ``ridegym serve`` server.

    Parameters
    ----------
    address:
        ZeroMQ endpoint of the server, e.g. ``"tcp://127.0.0.1:5555"``.
    num_envs:
        Number of sub-environments.
    timeout_s:
        Longest wait for any reply, seconds (a step of N envs must fit in it).
    env_id:
        Environment id (``hello`` lists what the server offers).
    per_env_settings:
        Optional list of ``num_envs`` settings dicts, one per sub-environment.
    token:
        The server's access token; default: the ``RIDEGYM_TOKEN`` environment variable, if
        set. A wrong or missing token raises :class:`RemoteError` with code
        ``"unauthorized"``.
    **settings:
        Episode settings for every sub-environment (same keys as the in-process env's
        reset options, e.g. ``k_f``, ``c_f``, ``c_r``).

    Like ``gymnasium.make_vec(..., vectorization_mode="vector_async")`` users expect:
    NEXT_STEP autoreset, float32 ``Box`` spaces, infos as dicts of arrays with ``_key``
    masks. ``reset(options=...)`` takes a dict (for all envs) or a list of dicts.
    """

    metadata = {"autoreset_mode": _NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        address: str,
        num_envs: int,
        timeout_s: float = 30.0,
        *,
        env_id: str = DEFAULT_ENV_ID,
        per_env_settings: Sequence[Mapping[str, Any]] | None = None,
        token: str | None = None,
        **settings: Any,
    ):
        if timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.address = address
        self.timeout_s = float(timeout_s)
        self._ids = itertools.count(1)
        self._ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context.instance()
        self._socket: zmq.Socket[bytes] | None = self._ctx.socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.connect(address)
        self.closed = False
        try:
            if token is None:
                token = os.environ.get(TOKEN_ENV_VAR)
            hello: dict[str, Any] = {"client": "ridegym.remote"}
            if token:
                hello["token"] = str(token)
            self.server_info = self._request("hello", hello)
            if per_env_settings is not None:
                if settings:
                    raise ValueError("give either per_env_settings or **settings, not both")
                settings_list = [dict(s) for s in per_env_settings]
            else:
                settings_list = [settings] if settings else []
            made = self._request(
                "make",
                {"env_id": env_id, "num_envs": int(num_envs), "settings": settings_list},
            )
        except BaseException:
            self._drop_socket()
            raise
        self.num_envs = int(made["num_envs"])
        self.single_observation_space = _box(made["observation"])
        self.single_action_space = _box(made["action"])
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._action_shape = (self.num_envs, *self.single_action_space.shape)
        self.spec = None
        self.render_mode = None

    # -- transport -------------------------------------------------------------------

    def _drop_socket(self) -> None:
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None

    def _request(self, kind: str, body: Mapping[str, Any]) -> dict[str, Any]:
        if self._socket is None:
            raise RemoteError("closed", "the connection is closed (after close() or a timeout)")
        request_id = next(self._ids)
        self._socket.send(encode_message(kind, request_id, body), copy=False)
        deadline_ms = int(self.timeout_s * 1000)
        while True:
            if not self._socket.poll(deadline_ms, zmq.POLLIN):
                self._drop_socket()
                raise RemoteTimeoutError(
                    "timeout",
                    f"no reply to {kind!r} from {self.address} within {self.timeout_s} s "
                    "(is `ridegym serve` running there?)",
                )
            frames = self._socket.recv_multipart()
            reply = decode_message(frames[-1])
            if reply["request_id"] != request_id:
                continue  # A late reply to a request that was given up on.
            if reply["kind"] == "error":
                b = reply["body"]
                raise RemoteError(str(b.get("code", "?")), str(b.get("message", "")))
            if reply["kind"] != kind:
                raise RemoteError("protocol", f"reply kind {reply['kind']!r} to {kind!r}")
            return reply["body"]

    # -- gymnasium API ---------------------------------------------------------------

    @staticmethod
    def _infos(m: Mapping[str, Any]) -> dict[str, Any]:
        return {name: decode_array(a) for name, a in m.items()}

    def reset(
        self, *, seed: int | None = None, options: Any = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets every sub-environment; ``seed`` seeds the whole vector env."""
        if seed is not None and not (0 <= int(seed) < 2**64):
            raise ValueError(f"seed must be in [0, 2**64), got {seed}")
        body = {"seed": None if seed is None else int(seed), "options": _settings_list(options)}
        reply = self._request("reset", body)
        return decode_array(reply["obs"]), self._infos(reply["infos"])

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every sub-environment (NEXT_STEP autoreset)."""
        a = np.asarray(actions, dtype=np.float32)
        if a.size != int(np.prod(self._action_shape)):
            raise ValueError(f"actions must have shape {self._action_shape}, got {a.shape}")
        reply = self._request("step", {"actions": encode_array(a.reshape(self._action_shape))})
        return (
            decode_array(reply["obs"]),
            decode_array(reply["reward"]),
            decode_array(reply["terminated"]),
            decode_array(reply["truncated"]),
            self._infos(reply["infos"]),
        )

    def reset_ended(self) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets now only the sub-environments whose episode ended in the last ``step``
        (stable-baselines3's immediate reset); the next ``step`` steps them instead of
        autoresetting. Returns all observations (the other rows as the last step left them)
        and the infos. Needs a server speaking protocol 1.1."""
        reply = self._request("reset_ended", {})
        return decode_array(reply["obs"]), self._infos(reply["infos"])

    def set_settings(self, index: int, **settings: Any) -> None:
        """Changes sub-environment ``index``'s settings from its next episode (its next
        reset or autoreset): the given keys replace its current values, the others stay.
        A refused value raises :class:`RemoteError` (``bad_settings``) and changes nothing.
        Needs a server speaking protocol 1.2."""
        if not 0 <= int(index) < self.num_envs:
            raise IndexError(f"sub-env index {index} out of range 0..{self.num_envs}")
        self._request("set_settings", {"env_index": int(index), "settings": dict(settings)})

    def ping(self) -> None:
        """Round trip to the server (keeps an idle client alive)."""
        self._request("ping", {})

    def close_extras(self, **kwargs: Any) -> None:
        """Frees the server-side envs and closes the socket."""
        if self._socket is not None:
            with contextlib.suppress(RemoteError):
                self._request("close", {})
            self._drop_socket()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self._drop_socket()
