"""Fair service across a server's peers: each gets an equal share of service (seconds or requests), whatever it sends.

The server answers one request at a time. In arrival order, a peer that sends expensive requests (a large batch, a
point count that runs without the trace) delays everyone behind it by their full cost. :class:`FairQueue` orders the
waiting requests instead by the service their peers have had, in the manner of a completely fair scheduler: every
peer has a virtual time, the service it has received (the caller's unit: seconds, or one per request); the next
request comes from the waiting peer with the smallest virtual time, and its service is added to that peer's
afterwards. A peer that sends cheap requests
(a robot asking for chunks) therefore waits at most for the one request in service, not for a queue of others.

A monotone clock follows the virtual time of the peers being served. A peer seen for the first time (or forgotten)
starts at the clock, not at zero, so opening new connections buys no more than a fair share; a known peer that was
idle (a synchronous client is idle between its requests) keeps its own virtual time but no less than
``credit_s`` below the clock, so it is served next when it asks, without banking unlimited credit. The state kept
is bounded by the peers with requests waiting plus the ``memory`` most recently served, and each peer may have at
most ``per_peer`` requests waiting (beyond that :meth:`FairQueue.push` refuses, and the caller answers with an
error at once).
"""

from __future__ import annotations

from collections import OrderedDict, deque
from typing import Any

__all__ = ["FairQueue"]


class FairQueue:
    """Waiting requests by peer, served smallest virtual time first (module docstring).

    ``push(peer, item)`` queues (False when the peer already has ``per_peer`` waiting), ``pop()`` returns the next
    ``(peer, item)``, ``charge(peer, seconds)`` adds the service it took. ``peer`` is any hashable key (the server
    uses the ZeroMQ identity of the connection)."""

    def __init__(self, per_peer: int = 8, memory: int = 1024, credit_s: float = 1.0):
        if per_peer < 1 or memory < 1 or not credit_s >= 0:
            raise ValueError(f"FairQueue needs per_peer >= 1, memory >= 1 and credit_s >= 0, got {per_peer}, "
                             f"{memory}, {credit_s}")
        self.per_peer, self.memory, self.credit_s = per_peer, memory, float(credit_s)
        self.clock = 0.0
        self._waiting: dict[Any, deque] = {}
        self._vtime: OrderedDict[Any, float] = OrderedDict()  # least recently served first
        self._arrival = 0
        self._order: dict[Any, int] = {}  # tie-break: the peer that queued first

    def __len__(self) -> int:
        return sum(len(q) for q in self._waiting.values())

    def push(self, peer: Any, item: Any) -> bool:
        queue = self._waiting.get(peer)
        if queue is None:
            own = self._vtime.get(peer)
            self._vtime[peer] = self.clock if own is None else max(own, self.clock - self.credit_s)
            self._vtime.move_to_end(peer)
            queue = self._waiting[peer] = deque()
            self._arrival += 1
            self._order[peer] = self._arrival
        if len(queue) >= self.per_peer:
            return False
        queue.append(item)
        return True

    def pop(self) -> tuple[Any, Any]:
        """The next request: the oldest of the waiting peer with the least service (IndexError when empty)."""
        if not self._waiting:
            raise IndexError("pop from an empty FairQueue")
        peer = min(self._waiting, key=lambda p: (self._vtime[p], self._order[p]))
        self.clock = max(self.clock, self._vtime[peer])
        queue = self._waiting[peer]
        item = queue.popleft()
        if not queue:
            del self._waiting[peer], self._order[peer]
        return peer, item

    def charge(self, peer: Any, seconds: float) -> None:
        """Add ``seconds`` (or any unit of service) to ``peer``; forget the least recently served idle peers beyond
        ``memory``."""
        self._vtime[peer] = self._vtime.get(peer, self.clock) + max(0.0, float(seconds))
        self._vtime.move_to_end(peer)
        while len(self._vtime) > self.memory + len(self._waiting):
            oldest = next(p for p in self._vtime if p not in self._waiting)
            del self._vtime[oldest]

    def state_size(self) -> int:
        """Peers remembered (waiting or recently served): bounded by ``memory`` plus the waiting ones."""
        return len(self._vtime)
