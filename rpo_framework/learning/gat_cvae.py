r"""The graph-attention CVAEs: the dense GAT blocks (:class:`DenseGATLayers`, the
encoder and decoder) and the models :class:`GATCVAE` (``joint_mask``, ``joint_trans``)
and :class:`IndepGATCVAE` (``indep_mask``).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn import Linear, ModuleList
from torch_geometric.nn.dense import DenseGATConv

from .cvae import POINT_CHANNELS, POSE_CHANNELS, PoseCVAE, _mlp, normalize_pose


def _full_adj(x: Tensor) -> Tensor:
    return x.new_ones(x.size(-2), x.size(-2))


# ------------------------------------------------------------------------------ GAT blocks


class DenseGATLayers(torch.nn.Module):
    r"""A stack of :class:`~torch_geometric.nn.dense.DenseGATConv` layers on the fully
    connected graph of each cloud (all-ones adjacency), with ReLU activations.

    With ``residual`` each layer adds a linear projection of its input,
    :math:`\mathbf{x}_i' = \mathrm{ReLU}(\mathrm{GAT}(\mathbf{X})_i + \mathbf{W}_r \mathbf{x}_i)`
    (as :class:`~torch_geometric.nn.GATConv`'s ``residual=True``). Attention over a complete
    graph averages every node's neighbourhood, i.e. the whole cloud, so without it the
    point features become nearly identical after a few layers and per-point outputs (the
    mask) cannot be told apart.

    Args:
        in_channels (int): Input features per point.
        hidden_channels (int): Output features of every layer.
        num_layers (int, optional): Number of layers. (default: :obj:`3`)
        heads (int, optional): Attention heads, averaged. (default: :obj:`1`)
        residual (bool, optional): Add the residual projections. (default: :obj:`True`)

    Shapes:
        - **input:** :math:`(B, N, F_{in})`
        - **output:** :math:`(B, N, F_{hidden})`
    """

    def __init__(self, in_channels: int, hidden_channels: int, num_layers: int = 3, heads: int = 1,
                 residual: bool = True):
        super().__init__()
        dims = [in_channels] + [hidden_channels] * num_layers
        self.convs = ModuleList([DenseGATConv(a, b, heads=heads, concat=False) for a, b in zip(dims[:-1], dims[1:])])
        self.res = ModuleList([Linear(a, b, bias=False) for a, b in zip(dims[:-1], dims[1:])]) if residual else None

    def reset_parameters(self) -> None:
        for module in (*self.convs, *(self.res or [])):
            module.reset_parameters()

    def forward(self, x: Tensor) -> Tensor:
        adj = _full_adj(x)
        for i, conv in enumerate(self.convs):
            h = conv(x, adj, add_loop=False)
            if self.res is not None:
                h = h + self.res[i](x)
            x = F.relu(h)
        return x


class GATEncoder(torch.nn.Module):
    r"""Graph-attention encoder of :math:`q(\mathbf{z} \mid X, \mathbf{y})`: DenseGATConv
    layers over the fully connected point graph, mean pooling and two linear heads for
    :math:`\mu` and :math:`\log \sigma^2`.

    Args:
        in_channels (int): Per-point input features (:math:`\bar{X}` and the repeated
            outputs :math:`\mathbf{y}`).
        hidden_channels (int): Width of the attention layers.
        latent_channels (int): Size :math:`L` of :math:`\mathbf{z}`.
        num_layers (int, optional): Attention layers. (default: :obj:`3`)
        heads (int, optional): Attention heads per layer (averaged). (default: :obj:`1`)

    Shapes:
        - **input:** point features :math:`(B, N, F_{in})`
        - **output:** ``(mu, logvar)``, each :math:`(B, L)`
    """

    def __init__(self, in_channels: int, hidden_channels: int, latent_channels: int, num_layers: int = 3,
                 heads: int = 1, residual: bool = True):
        super().__init__()
        self.layers = DenseGATLayers(in_channels, hidden_channels, num_layers, heads, residual)
        self.lin_mu = Linear(hidden_channels, latent_channels)
        self.lin_logvar = Linear(hidden_channels, latent_channels)

    def reset_parameters(self) -> None:
        for module in (self.layers, self.lin_mu, self.lin_logvar):
            module.reset_parameters()

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        g = self.layers(x).mean(dim=1)
        return self.lin_mu(g), self.lin_logvar(g)


class GATDecoder(torch.nn.Module):
    r"""Graph-attention decoder: :math:`W\bar{X} \oplus \mathbf{z}` per point, DenseGATConv
    layers, then output heads: a per-point contact-pose head (one :math:`T^{p_c}` for all
    arms per point), a per-point mask head (logits) and a mean-pooled subgoal head.

    Args:
        hidden_channels (int): Width of :math:`W\bar{X}` and of the attention layers.
        latent_channels (int): Size :math:`L` of :math:`\mathbf{z}`.
        num_layers (int, optional): Attention layers. (default: :obj:`3`)
        heads (int, optional): Attention heads per layer (averaged). (default: :obj:`1`)
        n_arms (int, optional): Arms of the contact head; :obj:`0` for no contact head.
            (default: :obj:`1`)
        mask (bool, optional): Whether to predict :math:`X_{mask}`. (default: :obj:`True`)
        subgoal (bool, optional): Whether to predict :math:`T^o`. (default: :obj:`True`)

    Shapes:
        - **input:** :math:`\bar{X}` :math:`(B, N, 6)`, :math:`\mathbf{z}` :math:`(B, L)`
        - **output:** dict with ``T_pc`` :math:`(B, N, A, 7)`, ``mask_logits``
          :math:`(B, N)`, ``T_o`` :math:`(B, 7)` (those enabled)
    """

    def __init__(self, hidden_channels: int, latent_channels: int, num_layers: int = 3, heads: int = 1,
                 n_arms: int = 1, mask: bool = True, subgoal: bool = True, residual: bool = True):
        super().__init__()
        self.n_arms = n_arms
        self.lin_in = Linear(POINT_CHANNELS, hidden_channels)
        self.layers = DenseGATLayers(hidden_channels + latent_channels, hidden_channels, num_layers, heads, residual)
        h = hidden_channels
        self.contact_head = _mlp([h, h, POSE_CHANNELS * n_arms]) if n_arms else None
        self.mask_head = _mlp([h, h // 2, 1]) if mask else None
        self.subgoal_head = _mlp([h, h, POSE_CHANNELS]) if subgoal else None

    def reset_parameters(self) -> None:
        for module in (self.lin_in, self.layers, self.contact_head, self.mask_head, self.subgoal_head):
            if module is not None:
                module.reset_parameters()

    def forward(self, x_bar: Tensor, z: Tensor) -> dict[str, Tensor]:
        B, N, _ = x_bar.shape
        x = self.layers(torch.cat([self.lin_in(x_bar), z.unsqueeze(1).expand(-1, N, -1)], dim=-1))
        out: dict[str, Tensor] = {}
        if self.contact_head is not None:
            out["T_pc"] = normalize_pose(self.contact_head(x).view(B, N, self.n_arms, POSE_CHANNELS))
        if self.mask_head is not None:
            out["mask_logits"] = self.mask_head(x).squeeze(-1)
        if self.subgoal_head is not None:
            out["T_o"] = normalize_pose(self.subgoal_head(x.mean(dim=1)))
        return out


# ------------------------------------------------------------------------------ GAT models


class GATCVAE(PoseCVAE):
    r"""The joint GAT CVAE of the paper: one shared latent for :math:`T^o`,
    :math:`T^{p_c}` and :math:`X_{mask}`.

    The encoder attends over :math:`\bar{X} \oplus T^o \oplus T^{p_c} \oplus X_{mask}`
    per point (the poses repeated for every point), mean-pools and predicts
    :math:`\mu, \log\sigma^2`. The decoder (:class:`GATDecoder`) predicts one contact pose
    per point, the mask per point and the subgoal from the pooled feature. At inference
    one of the per-point contact predictions is picked at random (paper, "CVAE Inference").

    Args:
        variant (str, optional): ``"joint_mask"`` (subgoal rotation from the predicted
            mask and ICP) or ``"joint_trans"`` (no mask: the predicted transform is the
            subgoal). (default: :obj:`"joint_mask"`)
        n_arms (int, optional): Palms in contact, 1 or 2. (default: :obj:`1`)
        latent (int, optional): Size of :math:`\mathbf{z}`. (default: :obj:`256`)
        hidden (int, optional): Width of the attention layers. (default: :obj:`128`)
        layers (int, optional): Attention layers in the encoder and in the decoder.
            (default: :obj:`3`)
        heads (int, optional): Attention heads per layer. (default: :obj:`1`)
        residual (bool, optional): Residual projections in the attention layers
            (:class:`DenseGATLayers`). (default: :obj:`True`)
        length_scale (float, optional): Metres per model unit (see :class:`PoseCVAE`).
            (default: :obj:`0.1`)

    Shapes:
        - **forward input:** :math:`\bar{X}` :math:`(B, N, 6)`, ``T_o`` :math:`(B, 7)`,
          ``T_pc`` :math:`(B, A, 7)`, ``mask`` :math:`(B, N)`
        - **forward output:** ``T_o`` :math:`(B, 7)`, ``T_pc`` :math:`(B, N, A, 7)`,
          ``mask_logits`` :math:`(B, N)`, ``mu``/``logvar``/``z`` :math:`(B, L)`
    """

    VARIANTS = ("joint_mask", "joint_trans")

    def __init__(self, variant: str = "joint_mask", n_arms: int = 1, latent: int = 256, hidden: int = 128,
                 layers: int = 3, heads: int = 1, residual: bool = True, length_scale: float = 0.1):
        super().__init__()
        if variant not in self.VARIANTS:
            raise ValueError(f"unknown GATCVAE variant {variant!r}; known: {list(self.VARIANTS)}")
        if n_arms not in (1, 2):
            raise ValueError(f"n_arms must be 1 or 2, got {n_arms}")
        self.variant, self.n_arms = variant, int(n_arms)
        self.latent, self.hidden, self.layers, self.heads = int(latent), int(hidden), int(layers), int(heads)
        self.residual, self.length_scale = bool(residual), float(length_scale)
        self.has_mask = variant == "joint_mask"
        self.latent_channels = self.latent
        in_channels = POINT_CHANNELS + POSE_CHANNELS * (1 + self.n_arms) + int(self.has_mask)
        self.encoder = GATEncoder(in_channels, self.hidden, self.latent, self.layers, self.heads, self.residual)
        self.decoder = GATDecoder(self.hidden, self.latent, self.layers, self.heads, n_arms=self.n_arms,
                                  mask=self.has_mask, subgoal=True, residual=self.residual)

    @property
    def hparams(self) -> dict[str, Any]:
        return dict(variant=self.variant, n_arms=self.n_arms, latent=self.latent, hidden=self.hidden,
                    layers=self.layers, heads=self.heads, residual=self.residual, length_scale=self.length_scale)

    def encode(self, x_bar: Tensor, T_o: Tensor, T_pc: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor]:
        N = x_bar.size(1)
        y = torch.cat([T_o, T_pc], dim=-1).unsqueeze(1).expand(-1, N, -1)
        parts = [x_bar, y] + ([mask.unsqueeze(-1)] if self.has_mask else [])
        return self.encoder(torch.cat(parts, dim=-1))

    def decode(self, x_bar: Tensor, z: Tensor) -> dict[str, Tensor]:
        return self.decoder(x_bar, z)


class IndepGATCVAE(PoseCVAE):
    r"""The independent baseline (``"indep_mask"``): two GAT CVAEs with their own latents,
    :math:`p(T^o, X_{mask} \mid X)\, p(T^{p_c} \mid X)`.

    The subgoal CVAE encodes :math:`\bar{X} \oplus T^o \oplus X_{mask}` and decodes
    :math:`T^o` and :math:`X_{mask}`; the contact CVAE encodes
    :math:`\bar{X} \oplus T^{p_c}` and decodes per-point :math:`T^{p_c}`. Their latents
    are concatenated, ``z = [z_subgoal, z_contact]``, so :math:`L = 2 \cdot` ``latent`` and
    the KL term of the concatenation is the sum of both.

    Args:
        n_arms (int, optional): Palms in contact, 1 or 2. (default: :obj:`1`)
        latent (int, optional): Latent size of each CVAE. (default: :obj:`128`)
        hidden (int, optional): Width of the attention layers. (default: :obj:`128`)
        layers (int, optional): Attention layers per encoder and decoder.
            (default: :obj:`3`)
        heads (int, optional): Attention heads per layer. (default: :obj:`1`)
        residual (bool, optional): Residual projections in the attention layers.
            (default: :obj:`True`)
        length_scale (float, optional): Metres per model unit. (default: :obj:`0.1`)

    Shapes:
        - **forward input:** as :class:`GATCVAE` (``mask`` required)
        - **forward output:** as :class:`GATCVAE`, with :math:`L = 2 \cdot` ``latent``
    """

    variant = "indep_mask"
    has_mask = True

    def __init__(self, n_arms: int = 1, latent: int = 128, hidden: int = 128, layers: int = 3, heads: int = 1,
                 residual: bool = True, length_scale: float = 0.1):
        super().__init__()
        if n_arms not in (1, 2):
            raise ValueError(f"n_arms must be 1 or 2, got {n_arms}")
        self.n_arms = int(n_arms)
        self.latent, self.hidden, self.layers, self.heads = int(latent), int(hidden), int(layers), int(heads)
        self.residual, self.length_scale = bool(residual), float(length_scale)
        self.latent_channels = 2 * self.latent
        h, L, n, r = self.hidden, self.latent, self.layers, self.residual
        self.subgoal_encoder = GATEncoder(POINT_CHANNELS + POSE_CHANNELS + 1, h, L, n, self.heads, r)
        self.subgoal_decoder = GATDecoder(h, L, n, self.heads, n_arms=0, mask=True, subgoal=True, residual=r)
        self.contact_encoder = GATEncoder(POINT_CHANNELS + POSE_CHANNELS * self.n_arms, h, L, n, self.heads, r)
        self.contact_decoder = GATDecoder(h, L, n, self.heads, n_arms=self.n_arms, mask=False, subgoal=False,
                                          residual=r)

    @property
    def hparams(self) -> dict[str, Any]:
        return dict(n_arms=self.n_arms, latent=self.latent, hidden=self.hidden, layers=self.layers,
                    heads=self.heads, residual=self.residual, length_scale=self.length_scale)

    def encode(self, x_bar: Tensor, T_o: Tensor, T_pc: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor]:
        N = x_bar.size(1)
        mu_s, lv_s = self.subgoal_encoder(
            torch.cat([x_bar, T_o.unsqueeze(1).expand(-1, N, -1), mask.unsqueeze(-1)], dim=-1))
        mu_c, lv_c = self.contact_encoder(torch.cat([x_bar, T_pc.unsqueeze(1).expand(-1, N, -1)], dim=-1))
        return torch.cat([mu_s, mu_c], dim=-1), torch.cat([lv_s, lv_c], dim=-1)

    def decode(self, x_bar: Tensor, z: Tensor) -> dict[str, Tensor]:
        z_s, z_c = z.split(self.latent, dim=-1)
        return {**self.subgoal_decoder(x_bar, z_s), **self.contact_decoder(x_bar, z_c)}
