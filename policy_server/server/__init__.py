"""openpi-compatible websocket policy server and client (msgpack + numpy, never pickle)."""
