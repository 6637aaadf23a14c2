"""sdp.serving.fair: equal shares of service whatever each peer sends, no head start for new connections, bounded
state and per-peer queues."""

import pytest

from sdp.serving.fair import FairQueue


def _serve(queue, costs, rounds):
    """Keep every peer backlogged; serve ``rounds`` requests, each costing its peer's cost; return the served
    counts."""
    served = dict.fromkeys(costs, 0)
    for peer in costs:
        queue.push(peer, 0)
    for _ in range(rounds):
        peer, _ = queue.pop()
        served[peer] += 1
        queue.charge(peer, costs[peer])
        queue.push(peer, 0)  # always another one waiting
    return served


def test_equal_time_not_equal_requests():
    served = _serve(FairQueue(), {"cheap": 1.0, "costly": 3.0}, 400)
    time_cheap, time_costly = served["cheap"] * 1.0, served["costly"] * 3.0
    assert abs(time_cheap - time_costly) <= 3.0  # equal service time, to one request
    assert served["cheap"] > 2.5 * served["costly"]


def test_a_cheap_client_among_costly_ones_gets_its_share_of_time_and_rarely_waits():
    """Four closed-loop clients (one request out at a time, as in the soak test): a good one whose requests cost
    0.1 s and three hostile ones at 0.3 s. In arrival order the good one would wait for all three every time."""
    q = FairQueue()
    costs = {"good": 0.1, "h1": 0.3, "h2": 0.3, "h3": 0.3}
    for peer in costs:
        q.push(peer, 0)
    busy = dict.fromkeys(costs, 0.0)
    waits, since_good = [], 0
    for _ in range(400):
        peer, _ = q.pop()
        q.charge(peer, costs[peer])
        busy[peer] += costs[peer]
        if peer == "good":
            waits.append(since_good)
            since_good = 0
        else:
            since_good += 1
        q.push(peer, 0)  # the client's next request
    share = busy["good"] / sum(busy.values())
    assert 0.23 <= share <= 0.27  # a quarter of the server's time: equal shares
    waits.sort()
    assert waits[len(waits) // 2] == 0  # the median good request waits for no other
    assert max(waits) <= 3


def test_new_connections_start_at_the_floor():
    q = FairQueue()
    _serve(q, {"a": 1.0, "b": 1.0}, 100)  # both now have about 50 s of service
    q.push("newcomer", 0)
    served = {"a": 0, "b": 0, "newcomer": 0}
    for _ in range(30):
        peer, _ = q.pop()
        served[peer] += 1
        q.charge(peer, 1.0)
        q.push(peer, 0)
    assert served["newcomer"] <= 11  # a fair third, not all 30 (a newcomer at zero would take every one)


def test_state_and_queues_are_bounded():
    q = FairQueue(per_peer=2, memory=10)
    assert q.push("a", 1) and q.push("a", 2) and not q.push("a", 3)  # per-peer cap
    for i in range(500):  # 500 identities, one request each, while "a" has its two waiting
        q.push(i, i)
        peer, _ = q.pop()
        q.charge(peer, 0.01)
        if peer == "a":
            q.push("a", 0)
    assert q.state_size() <= 10 + 2  # the memory plus the waiting peers
    assert len(q) <= 3
    with pytest.raises(ValueError):
        FairQueue(per_peer=0)
    empty = FairQueue()
    with pytest.raises(IndexError):
        empty.pop()
