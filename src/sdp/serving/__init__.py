"""Serving a trained policy over the network (``sdp serve``); the robot-side client and the wire format are the
torch-free package :mod:`sdp_client` (``sdp.client`` re-exports it).

- :mod:`.server`: :class:`~sdp.serving.server.PolicyServer`, one ZeroMQ ROUTER socket, any number of clients.
- :mod:`.bounded`: the bounded request reader (the token checked before the body is decoded).
- :mod:`.fair`: the per-connection fair queue.
- :mod:`.latency`: round-trip against local inference times (``sdp serve --bench``).
- :mod:`.soak`: the soak and abuse run.
"""
