r"""Batched point-cloud operators in plain PyTorch.

PyG's :func:`torch_geometric.nn.fps` and :func:`torch_geometric.nn.radius` need
``torch-cluster`` (or ``pyg-lib``), which has no wheels for this platform. The learned
samplers only ever see fixed-size clouds (:math:`N = 100` points), so dense batched
versions are both simpler and fast: every cloud of a batch has the same number of points
and the operators work on ``(B, N, 3)`` tensors.

* :func:`farthest_point_sample`: iterative farthest point sampling
  (`PointNet++ <https://arxiv.org/abs/1706.02413>`_), :math:`O(M \cdot N)` per cloud.
* :func:`radius`: for each centre, up to ``max_num_neighbors`` points within ``r``
  (the nearest ones when more are in range).
* :func:`radius_edge_index`: the same neighbourhoods as a PyG ``edge_index`` over the
  flattened batch, ready for :class:`torch_geometric.nn.PointNetConv`.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def farthest_point_sample(
    pos: Tensor,
    num_samples: int | None = None,
    ratio: float | None = None,
    random_start: bool = False,
    generator: torch.Generator | None = None,
) -> Tensor:
    r"""Farthest point sampling on a batch of equally sized clouds.

    Starts from point 0 of each cloud (or a random point when ``random_start``), then
    repeatedly adds the point farthest from the ones already chosen.

    Args:
        pos (torch.Tensor): Point positions :math:`(B, N, 3)` (or :math:`(N, 3)`).
        num_samples (int, optional): Number :math:`M` of points to keep.
        ratio (float, optional): Fraction of points to keep,
            :math:`M = \lceil \text{ratio} \cdot N \rceil`; exactly one of
            ``num_samples`` and ``ratio`` must be given. (default: :obj:`None`)
        random_start (bool, optional): Start from a random point instead of point 0.
            (default: :obj:`False`)
        generator (torch.Generator, optional): Generator for the random start.
            (default: :obj:`None`)

    Returns:
        torch.Tensor: Indices :math:`(B, M)` (or :math:`(M,)`) into the points, distinct
        within each cloud, in selection order.
    """
    squeeze = pos.dim() == 2
    if squeeze:
        pos = pos.unsqueeze(0)
    B, N, _ = pos.shape
    if (num_samples is None) == (ratio is None):
        raise ValueError("give exactly one of num_samples and ratio")
    if num_samples is None:
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        num_samples = int(math.ceil(ratio * N))
    if not 1 <= num_samples <= N:
        raise ValueError(f"num_samples must be in [1, {N}], got {num_samples}")

    idx = torch.empty(B, num_samples, dtype=torch.long, device=pos.device)
    if random_start:
        cur = torch.randint(N, (B,), generator=generator, device=pos.device)
    else:
        cur = torch.zeros(B, dtype=torch.long, device=pos.device)
    rows = torch.arange(B, device=pos.device)
    min_dist = torch.full((B, N), float("inf"), dtype=pos.dtype, device=pos.device)
    for k in range(num_samples):
        idx[:, k] = cur
        d = (pos - pos[rows, cur].unsqueeze(1)).pow(2).sum(-1)
        min_dist = torch.minimum(min_dist, d)
        cur = min_dist.argmax(dim=1)
    return idx.squeeze(0) if squeeze else idx


def radius(pos: Tensor, centers: Tensor, r: float, max_num_neighbors: int = 32) -> tuple[Tensor, Tensor]:
    r"""Neighbourhoods of radius ``r`` around ``centers``, per cloud of a batch.

    Args:
        pos (torch.Tensor): Points :math:`(B, N, 3)`.
        centers (torch.Tensor): Query centres :math:`(B, M, 3)`.
        r (float): Radius.
        max_num_neighbors (int, optional): At most this many neighbours :math:`K` per
            centre; when more points are within ``r``, the nearest are kept.
            (default: :obj:`32`)

    Returns:
        (torch.Tensor, torch.Tensor): Neighbour indices into ``pos`` :math:`(B, M, K)`
        with :math:`K = \min(\text{max\_num\_neighbors}, N)`, sorted by distance, and a
        boolean mask :math:`(B, M, K)` of those within ``r``.
    """
    if pos.dim() != 3 or centers.dim() != 3 or pos.size(0) != centers.size(0):
        raise ValueError(f"expected pos (B, N, 3) and centers (B, M, 3), got {tuple(pos.shape)}, {tuple(centers.shape)}")
    k = min(int(max_num_neighbors), pos.size(1))
    d2 = torch.cdist(centers, pos).pow(2)  # [B, M, N]
    dist2, index = d2.topk(k, dim=-1, largest=False, sorted=True)
    return index, dist2 <= r * r


def radius_edge_index(pos: Tensor, center_index: Tensor, r: float, max_num_neighbors: int = 32) -> Tensor:
    r"""PyG ``edge_index`` from points to the centres they are within ``r`` of.

    Clouds are flattened batch-major: point :math:`j` of cloud :math:`b` is node
    :math:`b N + j` of the source set, centre :math:`m` of cloud :math:`b` is node
    :math:`b M + m` of the target set; edges go source :math:`\rightarrow` target
    (``edge_index[0]`` sources, ``edge_index[1]`` targets), the layout
    :class:`torch_geometric.nn.PointNetConv` expects for a bipartite graph.

    Args:
        pos (torch.Tensor): Points :math:`(B, N, 3)`.
        center_index (torch.Tensor): Indices :math:`(B, M)` of the centres into the
            points (e.g. from :func:`farthest_point_sample`).
        r (float): Radius.
        max_num_neighbors (int, optional): See :func:`radius`. (default: :obj:`32`)

    Returns:
        torch.Tensor: ``edge_index`` :math:`(2, E)`.
    """
    B, N, _ = pos.shape
    M = center_index.size(1)
    centers = torch.gather(pos, 1, center_index.unsqueeze(-1).expand(-1, -1, pos.size(-1)))
    nbr, valid = radius(pos, centers, r, max_num_neighbors)
    src = nbr + (torch.arange(B, device=pos.device) * N).view(B, 1, 1)
    dst = (torch.arange(B * M, device=pos.device).view(B, M, 1)).expand_as(nbr)
    return torch.stack([src[valid], dst[valid]], dim=0)
