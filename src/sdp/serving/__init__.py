"""Serving a trained policy over the network (``sdp serve``) and the robot-side client.

- :mod:`.protocol`: the wire format (msgpack maps, arrays with dtype/shape headers; NumPy and msgpack only).
- :mod:`.server`: :class:`~sdp.serving.server.PolicyServer`, one ZeroMQ ROUTER socket, any number of clients.
- :mod:`.client`: :class:`~sdp.serving.client.PolicyClient` (also ``sdp.client``), synchronous or asynchronous
  control-step inference, importable without torch.
- :mod:`.latency`: round-trip against local inference times (``sdp serve --bench``).
"""
