"""``from sdp.client import PolicyClient``: the client of ``sdp serve`` for the robot computer (no torch needed).

See :mod:`sdp_client.client` for the synchronous and asynchronous control-step modes and
:mod:`sdp_client.protocol` for the wire format.
"""

from sdp_client.client import PolicyClient
from sdp_client.protocol import ProtocolError, RemoteError

__all__ = ["PolicyClient", "RemoteError", "ProtocolError"]
