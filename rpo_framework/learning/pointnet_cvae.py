r"""The PointNet++ CVAE baseline (``pointnet``): set abstraction on equally sized clouds,
the two-level backbone and :class:`PointNetCVAE`.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn import Linear
from torch_geometric.nn import PointNetConv

from .cvae import POINT_CHANNELS, POSE_CHANNELS, PoseCVAE, _mlp, normalize_pose
from .ops import farthest_point_sample, radius_edge_index


# -------------------------------------------------------------------------- PointNet++


class SetAbstraction(torch.nn.Module):
    r"""PointNet++ set abstraction on equally sized clouds: farthest point sampling,
    radius grouping and :class:`~torch_geometric.nn.PointNetConv` (max aggregation of
    ``local_nn`` over :math:`x_j \oplus (p_j - p_i)`).

    Args:
        ratio (float): Fraction of points kept as centres.
        r (float): Grouping radius (in the units of the positions).
        local_nn (torch.nn.Module): Network on neighbour features and offsets.
        max_num_neighbors (int, optional): Neighbours per centre. (default: :obj:`32`)

    Shapes:
        - **input:** features :math:`(B, N, F)`, positions :math:`(B, N, 3)`
        - **output:** features :math:`(B, M, F')`, positions :math:`(B, M, 3)`
    """

    def __init__(self, ratio: float, r: float, local_nn: torch.nn.Module, max_num_neighbors: int = 32):
        super().__init__()
        self.ratio, self.r, self.max_num_neighbors = float(ratio), float(r), int(max_num_neighbors)
        self.conv = PointNetConv(local_nn, add_self_loops=False)

    def reset_parameters(self) -> None:
        self.conv.reset_parameters()

    def forward(self, x: Tensor, pos: Tensor) -> tuple[Tensor, Tensor]:
        B, N, _ = pos.shape
        idx = farthest_point_sample(pos, ratio=self.ratio)
        M = idx.size(1)
        edge_index = radius_edge_index(pos, idx, self.r, self.max_num_neighbors)
        pos_dst = torch.gather(pos, 1, idx.unsqueeze(-1).expand(-1, -1, 3))
        out = self.conv((x.reshape(B * N, -1), None), (pos.reshape(B * N, 3), pos_dst.reshape(B * M, 3)),
                        edge_index)
        return out.view(B, M, -1), pos_dst

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(ratio={self.ratio}, r={self.r}, local_nn={self.conv.local_nn})"


class PointNetBackbone(torch.nn.Module):
    r"""Two set-abstraction levels and a global PointNet layer with max pooling.

    Args:
        in_channels (int): Per-point input features.
        hidden (int): Base width :math:`h`: SA levels output :math:`h` and :math:`2h`,
            the global feature has :math:`2h` channels.
        ratios (tuple of float): Centre fractions of the two levels.
        radii (tuple of float): Grouping radii of the two levels (in the units of the
            positions).
        max_num_neighbors (int): Neighbours per centre.

    Shapes:
        - **input:** features :math:`(B, N, F)`, positions :math:`(B, N, 3)`
        - **output:** global feature :math:`(B, 2h)`
    """

    def __init__(self, in_channels: int, hidden: int, ratios: tuple[float, float], radii: tuple[float, float],
                 max_num_neighbors: int):
        super().__init__()
        h = hidden
        self.sa1 = SetAbstraction(ratios[0], radii[0], _mlp([in_channels + 3, h // 2, h]), max_num_neighbors)
        self.sa2 = SetAbstraction(ratios[1], radii[1], _mlp([h + 3, h, 2 * h]), max_num_neighbors)
        self.global_nn = _mlp([2 * h + 3, 2 * h, 2 * h])
        self.out_channels = 2 * h

    def reset_parameters(self) -> None:
        for module in (self.sa1, self.sa2, self.global_nn):
            module.reset_parameters()

    def forward(self, x: Tensor, pos: Tensor) -> Tensor:
        x, pos = self.sa1(x, pos)
        x, pos = self.sa2(F.relu(x), pos)
        x = self.global_nn(torch.cat([F.relu(x), pos], dim=-1))
        return x.max(dim=1).values


class PointNetCVAE(PoseCVAE):
    r"""The PointNet++ CVAE baseline of the paper (joint, with mask).

    Encoder: :math:`\bar{X} \oplus T^o \oplus T^{p_c} \oplus X_{mask}` per point through
    :class:`PointNetBackbone` (positions are the centred points), linear heads for
    :math:`\mu, \log\sigma^2`. Decoder: :math:`\bar{X} \oplus \mathbf{z}` per point
    through another backbone; fully connected heads on the global feature predict one
    :math:`T^{p_c}` and :math:`T^o`, and a third head on the global feature concatenated
    to each point of :math:`\bar{X}` predicts the mask logits.

    Args:
        n_arms (int, optional): Palms in contact, 1 or 2. (default: :obj:`1`)
        latent (int, optional): Size of :math:`\mathbf{z}`. (default: :obj:`256`)
        hidden (int, optional): Base width :math:`h` of the backbones. (default: :obj:`128`)
        ratios (tuple of float, optional): Centre fractions of the two SA levels.
            (default: :obj:`(0.5, 0.25)`)
        radii (tuple of float, optional): Grouping radii in metres (object scale).
            (default: :obj:`(0.04, 0.08)`)
        max_num_neighbors (int, optional): Neighbours per centre. (default: :obj:`32`)
        length_scale (float, optional): Metres per model unit. (default: :obj:`0.1`)

    Shapes:
        - **forward input:** as :class:`GATCVAE`
        - **forward output:** ``T_o`` :math:`(B, 7)`, ``T_pc`` :math:`(B, 1, A, 7)`,
          ``mask_logits`` :math:`(B, N)`, ``mu``/``logvar``/``z`` :math:`(B, L)`
    """

    variant = "pointnet"
    has_mask = True

    def __init__(self, n_arms: int = 1, latent: int = 256, hidden: int = 128,
                 ratios: tuple[float, float] = (0.5, 0.25), radii: tuple[float, float] = (0.04, 0.08),
                 max_num_neighbors: int = 32, length_scale: float = 0.1):
        super().__init__()
        if n_arms not in (1, 2):
            raise ValueError(f"n_arms must be 1 or 2, got {n_arms}")
        self.n_arms, self.latent, self.hidden = int(n_arms), int(latent), int(hidden)
        self.ratios = tuple(float(r) for r in ratios)
        self.radii = tuple(float(r) for r in radii)
        self.max_num_neighbors = int(max_num_neighbors)
        self.length_scale = float(length_scale)
        self.latent_channels = self.latent
        enc_in = POINT_CHANNELS + POSE_CHANNELS * (1 + self.n_arms) + 1
        radii_model = tuple(r / self.length_scale for r in self.radii)  # the backbones see model units
        self.encoder = PointNetBackbone(enc_in, self.hidden, self.ratios, radii_model, self.max_num_neighbors)
        g = self.encoder.out_channels
        self.lin_mu = Linear(g, self.latent)
        self.lin_logvar = Linear(g, self.latent)
        self.decoder = PointNetBackbone(POINT_CHANNELS + self.latent, self.hidden, self.ratios, radii_model,
                                        self.max_num_neighbors)
        h = self.hidden
        self.contact_head = _mlp([g, h, POSE_CHANNELS * self.n_arms])
        self.subgoal_head = _mlp([g, h, POSE_CHANNELS])
        self.mask_head = _mlp([g + POINT_CHANNELS, h, 1])

    @property
    def hparams(self) -> dict[str, Any]:
        return dict(n_arms=self.n_arms, latent=self.latent, hidden=self.hidden, ratios=list(self.ratios),
                    radii=list(self.radii), max_num_neighbors=self.max_num_neighbors, length_scale=self.length_scale)

    def encode(self, x_bar: Tensor, T_o: Tensor, T_pc: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor]:
        N = x_bar.size(1)
        y = torch.cat([T_o, T_pc], dim=-1).unsqueeze(1).expand(-1, N, -1)
        g = self.encoder(torch.cat([x_bar, y, mask.unsqueeze(-1)], dim=-1), x_bar[..., :3].contiguous())
        return self.lin_mu(g), self.lin_logvar(g)

    def decode(self, x_bar: Tensor, z: Tensor) -> dict[str, Tensor]:
        B, N, _ = x_bar.shape
        g = self.decoder(torch.cat([x_bar, z.unsqueeze(1).expand(-1, N, -1)], dim=-1), x_bar[..., :3].contiguous())
        T_pc = normalize_pose(self.contact_head(g).view(B, 1, self.n_arms, POSE_CHANNELS))
        mask_logits = self.mask_head(torch.cat([g.unsqueeze(1).expand(-1, N, -1), x_bar], dim=-1)).squeeze(-1)
        return {"T_pc": T_pc, "mask_logits": mask_logits, "T_o": normalize_pose(self.subgoal_head(g))}
