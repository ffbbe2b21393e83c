"""openpi-compatible websocket policy server and client (msgpack + numpy, never pickle).

- :mod:`.codec`: msgpack-numpy frames, byte-compatible with openpi (``packb``, ``unpackb``).
- :mod:`.schema`: observation checks against a policy's ``observation_spec``.
- :mod:`.server`: :class:`PolicyServer` (asyncio) and :class:`ServerThread`.
- :mod:`.client`: :class:`WebsocketClientPolicy` (a :class:`policy_server.policy.Policy`).
- :mod:`.config`: :class:`ServerConfig`, :class:`ClientConfig` (section ``server``).

Submodules are imported on use so that ``import policy_server.server.config`` stays light.
"""
