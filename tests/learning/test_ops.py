"""Torch farthest point sampling and radius grouping against brute force."""

import numpy as np
import pytest
import torch

from rpo_framework.learning.ops import farthest_point_sample, radius, radius_edge_index


def reference_fps(P: np.ndarray, m: int) -> list[int]:
    chosen = [0]
    d = np.linalg.norm(P - P[0], axis=1)
    for _ in range(m - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(P - P[i], axis=1))
    return chosen


def test_fps_matches_reference_and_is_batched():
    pos = torch.rand(3, 50, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    idx = farthest_point_sample(pos, ratio=0.5)
    assert idx.shape == (3, 25)
    for b in range(3):
        assert idx[b].tolist() == reference_fps(pos[b].numpy(), 25)
        assert len(set(idx[b].tolist())) == 25
    assert farthest_point_sample(pos[0], num_samples=7).shape == (7,)


def test_fps_random_start_and_bad_arguments():
    pos = torch.rand(2, 20, 3)
    g = torch.Generator().manual_seed(3)
    idx = farthest_point_sample(pos, num_samples=5, random_start=True, generator=g)
    assert idx.shape == (2, 5)
    with pytest.raises(ValueError):
        farthest_point_sample(pos)
    with pytest.raises(ValueError):
        farthest_point_sample(pos, num_samples=21)


def test_radius_matches_brute_force():
    g = torch.Generator().manual_seed(1)
    pos = torch.rand(2, 40, 3, generator=g, dtype=torch.float64)
    centers = pos[:, :5]
    nbr, valid = radius(pos, centers, r=0.3, max_num_neighbors=40)
    for b in range(2):
        for m in range(5):
            d = torch.linalg.norm(pos[b] - centers[b, m], dim=-1)
            expected = set(torch.nonzero(d <= 0.3).flatten().tolist())
            assert set(nbr[b, m][valid[b, m]].tolist()) == expected
    nbr, valid = radius(pos, centers, r=10.0, max_num_neighbors=4)  # capped: the 4 nearest
    d = torch.cdist(centers, pos)
    assert torch.equal(nbr, d.topk(4, largest=False).indices)


def test_radius_edge_index_is_bipartite_over_the_flat_batch():
    pos = torch.rand(2, 30, 3, generator=torch.Generator().manual_seed(2))
    idx = farthest_point_sample(pos, num_samples=6)
    ei = radius_edge_index(pos, idx, r=0.25, max_num_neighbors=8)
    src, dst = ei
    assert ei.shape[0] == 2 and src.max() < 60 and dst.max() < 12
    assert torch.all(src // 30 == dst // 6)  # edges stay inside their cloud
    for m in range(12):  # every centre is its own neighbour
        b, k = divmod(m, 6)
        assert (b * 30 + idx[b, k]).item() in src[dst == m].tolist()
    centre_pos = pos.reshape(-1, 3)[(idx + torch.tensor([[0], [30]])).reshape(-1)]
    assert torch.all(torch.linalg.norm(pos.reshape(-1, 3)[src] - centre_pos[dst], dim=-1) <= 0.25 + 1e-6)
