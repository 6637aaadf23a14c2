"""``from sdp.client import PolicyClient``: the client of ``sdp serve`` for the robot computer (no torch needed).

See :mod:`sdp.serving.client` for the synchronous and asynchronous control-step modes and
:mod:`sdp.serving.protocol` for the wire format.
"""

from sdp.serving.client import PolicyClient
from sdp.serving.protocol import ProtocolError, RemoteError

__all__ = ["PolicyClient", "RemoteError", "ProtocolError"]
