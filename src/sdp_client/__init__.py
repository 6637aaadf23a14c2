"""The robot-side client of ``sdp serve``, on NumPy, msgpack and pyzmq only (no torch, no MuJoCo).

It ships in two distributions from this one source: the full ``spherical-diffusion-policy`` (where ``sdp.client``
re-exports it) and ``sdp-client`` (``clients/python``: ``pip install ./clients/python`` on a robot computer).

- :mod:`.protocol`: the wire format (msgpack maps, arrays with dtype/shape headers).
- :mod:`.client`: :class:`~sdp_client.client.PolicyClient`, synchronous or asynchronous control-step inference.
- :mod:`.chunking`: the bookkeeping of real-time chunking (the previous chunk re-indexed for the next request).
- :mod:`.keys`: the observation keys every policy, dataset and request uses.
"""

from .client import PolicyClient
from .keys import OBS_KEYS
from .protocol import ProtocolError, RemoteError

__all__ = ["PolicyClient", "RemoteError", "ProtocolError", "OBS_KEYS"]
