"""Batched farthest point sampling and k-nearest-neighbour graphs in plain PyTorch.

Both are geometric, so they commute with rotations, translations and re-orderings of the input points (up to exact
ties in distance, which continuous data does not have):

- :func:`farthest_point_sampling` starts from the point farthest from the centroid (rotation invariant, no random
  start) and returns one ordering whose prefixes are the samples of every level: farthest point sampling of a
  prefix, started from the same point, is that prefix's own prefix, so one run serves the whole hierarchy.
- :func:`knn` finds, for every target, its ``k`` nearest source points other than itself, through squared distances
  and ``topk``; neighbours at zero distance (the target itself, duplicate points) are flagged invalid.

Reference paths with Python loops (:func:`farthest_point_sampling_reference`, :func:`knn_reference`) sit beside
them for the tests.
"""

from __future__ import annotations

import torch

from sdp.so3 import full_precision

__all__ = ["farthest_point_sampling", "farthest_point_sampling_reference", "knn", "knn_reference", "gather_points"]


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows of ``x (B, N, ...)`` at ``idx (B, *I)`` (long, values in ``[0, N)``) -> ``(B, *I, ...)``."""
    B, N = x.shape[:2]
    flat = (idx + (torch.arange(B, device=x.device) * N).view(-1, *([1] * (idx.dim() - 1)))).reshape(-1)
    return x.reshape(B * N, -1).index_select(0, flat).view(*idx.shape, *x.shape[2:])


@torch.no_grad()
def farthest_point_sampling(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Deterministic farthest point sampling: ``xyz (B, N, 3)`` -> indices ``(B, m)`` (long), in pick order.

    The first pick is the point farthest from the centroid; every next pick maximises the distance to the points
    picked so far. The first ``m'`` entries are the farthest point sample of size ``m'`` of the whole cloud, and also
    the farthest point sample of size ``m'`` of the first ``m`` picks (same start), so one call serves every level of a
    hierarchy that keeps prefixes. The loop runs over picks, batched over samples. Not differentiable (indices).
    """
    if xyz.dim() != 3 or xyz.shape[-1] != 3:
        raise ValueError(f"farthest_point_sampling expects xyz of shape (B, N, 3), got {tuple(xyz.shape)}")
    B, N, _ = xyz.shape
    if not 1 <= m <= N:
        raise ValueError(f"cannot pick {m} of {N} points")
    centroid = xyz.mean(dim=1, keepdim=True)  # (B, 1, 3)
    cur = (xyz - centroid).pow(2).sum(-1).argmax(-1)  # (B,)
    out = torch.empty(B, m, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), dtype=xyz.dtype, device=xyz.device)
    planar = xyz.transpose(1, 2).contiguous()  # (B, 3, N): the per-pick distance is three contiguous row operations
    diff = torch.empty_like(planar)
    for i in range(m):
        out[:, i] = cur
        picked = planar.gather(2, cur.view(B, 1, 1).expand(B, 3, 1))  # (B, 3, 1)
        torch.sub(planar, picked, out=diff)
        torch.minimum(dist, diff.square_().sum(1), out=dist)  # (B, N) squared distance to the picked set
        cur = dist.argmax(-1)
    return out


@torch.no_grad()
def farthest_point_sampling_reference(xyz: torch.Tensor, m: int, start: torch.Tensor | None = None) -> torch.Tensor:
    """Plain per-sample, per-pick loop; equals :func:`farthest_point_sampling`. ``start (B,)`` overrides the first
    pick."""
    out = []
    for b in range(xyz.shape[0]):
        p = xyz[b]
        first = int(start[b]) if start is not None else int((p - p.mean(0)).norm(dim=-1).argmax())
        picks = [first]
        dist = (p - p[first]).norm(dim=-1)
        while len(picks) < m:
            nxt = int(dist.argmax())
            picks.append(nxt)
            dist = torch.minimum(dist, (p - p[nxt]).norm(dim=-1))
        out.append(torch.tensor(picks, dtype=torch.long))
    return torch.stack(out).to(xyz.device)


@torch.no_grad()
def knn(
    targets: torch.Tensor,
    sources: torch.Tensor,
    k: int,
    self_index: torch.Tensor | None = None,
    eps: float = 1e-9,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``k`` nearest sources of every target: ``targets (B, T, 3)``, ``sources (B, S, 3)`` -> ``idx, valid (B, T, k')``.

    ``k' = min(k, S)``; neighbours come sorted by distance. ``self_index (B, T)`` (optional) names each target's own row
    among the sources, which is never chosen. ``valid`` is false for neighbours closer than ``eps`` metres (duplicates)
    and for padding when fewer than ``k'`` other sources exist; callers must ignore those edges.
    """
    if targets.dim() != 3 or sources.dim() != 3 or targets.shape[-1] != 3 or sources.shape[-1] != 3:
        raise ValueError(f"knn expects (B, T, 3) and (B, S, 3), got {tuple(targets.shape)} and {tuple(sources.shape)}")
    S = sources.shape[1]
    k = min(k, S)
    # ranking key |s|^2 - 2 t.s (B, T, S) = squared distance minus the row constant |t|^2: one batched product, no
    # (B, T, S, 3) intermediate
    with full_precision(sources.device):  # neighbour ranks from full-precision distances, also under autocast
        d2 = torch.baddbmm(sources.pow(2).sum(-1)[:, None, :], targets, sources.transpose(1, 2), alpha=-2.0)
    if self_index is not None:
        d2.scatter_(2, self_index[:, :, None], float("inf"))
    d2k, idx = d2.topk(k, dim=-1, largest=False)  # (B, T, k)
    # exact distances of the chosen pairs decide validity (the expansion above can leave ~1e-7 for a duplicate)
    r = gather_points(sources, idx) - targets[:, :, None, :]  # (B, T, k, 3)
    valid = torch.isfinite(d2k) & (r.pow(2).sum(-1) > eps * eps)
    return idx, valid


@torch.no_grad()
def knn_reference(targets: torch.Tensor, sources: torch.Tensor, k: int, self_index: torch.Tensor | None = None,
                  eps: float = 1e-9) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-target loop with exact distances and a full sort; equals :func:`knn` on inputs without ties."""
    B, T, _ = targets.shape
    k = min(k, sources.shape[1])
    idx = torch.zeros(B, T, k, dtype=torch.long)
    valid = torch.zeros(B, T, k, dtype=torch.bool)
    for b in range(B):
        for t in range(T):
            d = (sources[b] - targets[b, t]).norm(dim=-1)
            if self_index is not None:
                d[self_index[b, t]] = float("inf")
            order = torch.sort(d).indices[:k]
            idx[b, t] = order
            valid[b, t] = torch.isfinite(d[order]) & (d[order] > eps)
    return idx.to(targets.device), valid.to(targets.device)
