r"""Conditional VAE skill samplers over point clouds.

The models of `"A Long Horizon Planning Framework for Manipulating Rigid Pointcloud
Objects" <https://anthonysimeonov.github.io/rpo-planning-framework/>`_ (Simeonov et al.,
CoRL 2020; appendix "Model Architecture based on Graph Attention Networks" and
"... PointNet++"). A CVAE models
:math:`p(T^o, T^{p_c}, X_{mask} \mid X)`; at planning time latents
:math:`\mathbf{z} \sim \mathcal{N}(\mathbf{0}, \mathbf{I})` are decoded into proposals.

Conventions shared by every model:

* Inputs are the paper's :math:`\bar{X}` (:func:`rpo_framework.geometry.centered_features`),
  a :math:`(B, N, 6)` tensor of centred points :math:`p_i - c` concatenated with the
  centroid :math:`c`.
* Poses are 7-vectors ``(x, y, z, qx, qy, qz, qw)`` in the *centred frame* of the cloud
  (:mod:`rpo_framework.learning.data`): a contact pose's position is relative to the
  centroid, a subgoal is the transform about the centroid (its translation is the
  centroid's displacement). Quaternions are regressed unnormalised and normalised after
  prediction, so every returned quaternion has unit norm.
* :meth:`forward` (training) returns ``T_o`` :math:`(B, 7)`, ``T_pc`` :math:`(B, P, A, 7)`
  (:math:`P = N` per-point predictions for the GAT models, :math:`P = 1` for PointNet++;
  :math:`A` arms), ``mask_logits`` :math:`(B, N)` for the mask variants, and the posterior
  ``mu``/``logvar`` :math:`(B, L)`. In training mode the latent is the reparameterised
  sample :math:`\mu + \sigma \epsilon`, in evaluation mode :math:`\mu`
  (as PyG's :class:`~torch_geometric.nn.models.VGAE`).
* :meth:`sample` decodes prior samples (inference): the same keys without the posterior,
  ``mask`` probabilities instead of logits, and the latent ``z``.

The GAT layers run on the fully connected point graph with
:class:`~torch_geometric.nn.dense.DenseGATConv` and an all-ones adjacency, 30-50x faster
than sparse :class:`~torch_geometric.nn.GATConv` on 100-point graphs. PointNet++ set
abstraction uses :class:`~torch_geometric.nn.PointNetConv` with the torch farthest point
sampling and radius grouping of :mod:`rpo_framework.learning.ops`.
"""

from __future__ import annotations

import abc
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor
from torch.nn import Linear, ModuleList
from torch_geometric.nn import MLP, PointNetConv
from torch_geometric.nn.dense import DenseGATConv
from torch_geometric.nn.inits import reset

from .ops import farthest_point_sample, radius_edge_index

#: Feature channels of :math:`\bar{X}`: centred point (3) and centroid (3).
POINT_CHANNELS = 6
#: Channels of a pose 7-vector.
POSE_CHANNELS = 7
#: Upper bound of the predicted log-variance (numerical safety, as PyG's VGAE).
MAX_LOGVAR = 10.0


def normalize_pose(raw: Tensor) -> Tensor:
    r"""Normalise the quaternion part of pose 7-vectors :math:`(\ldots, 7)`."""
    return torch.cat([raw[..., :3], F.normalize(raw[..., 3:], dim=-1, eps=1e-8)], dim=-1)


def _mlp(channels: list[int]) -> MLP:
    return MLP(channels, act="relu", norm=None, plain_last=True)


def _full_adj(x: Tensor) -> Tensor:
    return x.new_ones(x.size(-2), x.size(-2))


class PoseCVAE(torch.nn.Module, abc.ABC):
    r"""Base class of the skill CVAEs: reparameterisation, :meth:`forward` and
    :meth:`sample` on top of the subclasses' :meth:`encode` and :meth:`decode`.

    Subclasses set :obj:`variant`, :obj:`n_arms`, :obj:`has_mask`,
    :obj:`latent_channels` (the size of :math:`\mathbf{z}`), :obj:`length_scale` and
    :obj:`hparams` (the constructor arguments, stored in checkpoints).

    :meth:`forward` and :meth:`sample` take and return lengths in metres; inside, every
    length (:math:`\bar{X}` and the pose positions) is divided by :obj:`length_scale`
    (default 0.1 m), so that the networks see values of order one: the offsets of a
    10 cm object's points from its centroid are a few centimetres, too small a signal next
    to the centroid feature (about 0.4 m) for the per-point mask to be learned quickly.
    :meth:`encode` and :meth:`decode` work in these model units.
    """

    variant: str
    n_arms: int
    has_mask: bool
    latent_channels: int
    length_scale: float

    @property
    @abc.abstractmethod
    def hparams(self) -> dict[str, Any]:
        raise NotImplementedError

    @abc.abstractmethod
    def encode(self, x_bar: Tensor, T_o: Tensor, T_pc: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor]:
        r"""Posterior :math:`q(\mathbf{z} \mid X, \mathbf{y})` as ``(mu, logvar)``, each
        :math:`(B, L)`; inputs in model units, ``T_pc`` flattened to :math:`(B, 7A)`."""
        raise NotImplementedError

    @abc.abstractmethod
    def decode(self, x_bar: Tensor, z: Tensor) -> dict[str, Tensor]:
        r"""Predictions ``T_o``, ``T_pc`` (and ``mask_logits``) from :math:`\bar{X}` and
        latents :math:`(B, L)`, in model units."""
        raise NotImplementedError

    def reset_parameters(self) -> None:
        r"""Resets all learnable parameters of the module."""
        for child in self.children():
            reset(child)

    def _check_inputs(self, x_bar: Tensor, T_o: Tensor, T_pc: Tensor, mask: Tensor | None) -> tuple[Tensor, Tensor]:
        if x_bar.dim() != 3 or x_bar.size(-1) != POINT_CHANNELS:
            raise ValueError(f"x_bar must have shape (B, N, {POINT_CHANNELS}), got {tuple(x_bar.shape)}")
        B, N = x_bar.shape[:2]
        T_pc = T_pc.reshape(B, -1)
        if T_o.shape != (B, POSE_CHANNELS) or T_pc.size(1) != POSE_CHANNELS * self.n_arms:
            raise ValueError(f"expected T_o (B, 7) and T_pc (B, {self.n_arms}, 7), got {tuple(T_o.shape)}, "
                             f"{tuple(T_pc.shape)}")
        if self.has_mask:
            if mask is None or mask.shape != (B, N):
                raise ValueError(f"the {self.variant} model needs a mask of shape (B, N) = {(B, N)}")
            mask = mask.to(x_bar.dtype)
        return T_pc, mask

    def _scale_poses(self, poses: Tensor, factor: float) -> Tensor:
        r"""Multiply the positions of pose 7-vectors :math:`(\ldots, 7k)` by ``factor``."""
        shape = poses.shape
        v = poses.reshape(*shape[:-1], -1, POSE_CHANNELS)
        return torch.cat([v[..., :3] * factor, v[..., 3:]], dim=-1).reshape(shape)

    def _output_to_metres(self, out: dict[str, Tensor]) -> dict[str, Tensor]:
        for key in ("T_o", "T_pc"):
            if key in out:
                out[key] = self._scale_poses(out[key], self.length_scale)
        return out

    def reparameterize(self, mu: Tensor, logvar: Tensor, generator: torch.Generator | None = None) -> Tensor:
        r""":math:`\mu + \sigma \epsilon` in training mode, :math:`\mu` in evaluation mode."""
        if not self.training:
            return mu
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype, device=mu.device)
        return mu + eps * torch.exp(0.5 * logvar)

    def forward(self, x_bar: Tensor, T_o: Tensor, T_pc: Tensor, mask: Tensor | None = None,
                generator: torch.Generator | None = None) -> dict[str, Tensor]:
        r"""Encode the ground truth, sample the posterior and decode (training pass).

        Args:
            x_bar (torch.Tensor): :math:`\bar{X}` :math:`(B, N, 6)`.
            T_o (torch.Tensor): Subgoals :math:`(B, 7)` (centred frame, metres).
            T_pc (torch.Tensor): Contact poses :math:`(B, A, 7)` (centred frame).
            mask (torch.Tensor, optional): :math:`X_{mask}` :math:`(B, N)`, required by the
                mask variants. (default: :obj:`None`)
            generator (torch.Generator, optional): Source of the reparameterisation noise.
                (default: :obj:`None`)

        Returns:
            dict: ``T_o``, ``T_pc``, (``mask_logits``), ``mu``, ``logvar``, ``z``.
        """
        T_pc, mask = self._check_inputs(x_bar, T_o, T_pc, mask)
        k = 1.0 / self.length_scale
        x_bar = x_bar * k
        mu, logvar = self.encode(x_bar, self._scale_poses(T_o, k), self._scale_poses(T_pc, k), mask)
        logvar = logvar.clamp(max=MAX_LOGVAR)
        z = self.reparameterize(mu, logvar, generator)
        out = self._output_to_metres(self.decode(x_bar, z))
        out.update(mu=mu, logvar=logvar, z=z)
        return out

    @torch.no_grad()
    def sample(self, x_bar: Tensor, n_or_z: int | Tensor, generator: torch.Generator | None = None) -> dict[str, Tensor]:
        r"""Decode latents drawn from the prior :math:`\mathcal{N}(\mathbf{0}, \mathbf{I})`.

        Args:
            x_bar (torch.Tensor): :math:`\bar{X}` of one cloud :math:`(N, 6)` (or
                :math:`(1, N, 6)`), repeated for every latent, or one per latent
                :math:`(B, N, 6)`.
            n_or_z (int or torch.Tensor): Number :math:`B` of latents to draw, or the
                latents :math:`(B, L)` themselves.
            generator (torch.Generator, optional): Source of the latents (a seeded
                generator makes the proposals reproducible). (default: :obj:`None`)

        Returns:
            dict: ``T_o`` :math:`(B, 7)`, ``T_pc`` :math:`(B, P, A, 7)`, ``mask``
            :math:`(B, N)` probabilities for the mask variants, ``z`` :math:`(B, L)`.
        """
        if x_bar.dim() == 2:
            x_bar = x_bar.unsqueeze(0)
        if x_bar.dim() != 3 or x_bar.size(-1) != POINT_CHANNELS:
            raise ValueError(f"x_bar must have shape (N, 6) or (B, N, 6), got {tuple(x_bar.shape)}")
        x_bar = x_bar / self.length_scale
        if isinstance(n_or_z, Tensor):
            z = n_or_z.to(dtype=x_bar.dtype, device=x_bar.device)
            if z.dim() != 2 or z.size(1) != self.latent_channels:
                raise ValueError(f"z must have shape (B, {self.latent_channels}), got {tuple(z.shape)}")
        else:
            n = int(n_or_z)
            if n < 1:
                raise ValueError(f"the number of samples must be positive, got {n}")
            z = torch.randn(n, self.latent_channels, generator=generator, dtype=x_bar.dtype, device=x_bar.device)
        B = z.size(0)
        if x_bar.size(0) == 1 and B != 1:
            x_bar = x_bar.expand(B, -1, -1)
        elif x_bar.size(0) != B:
            raise ValueError(f"{x_bar.size(0)} clouds for {B} latents")
        out = self._output_to_metres(self.decode(x_bar, z))
        if "mask_logits" in out:
            out["mask"] = torch.sigmoid(out.pop("mask_logits"))
        out["z"] = z
        return out

    def hparams_repr(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.hparams.items())

    def __repr__(self) -> str:
        n_params = sum(p.numel() for p in self.parameters())
        return f"{self.__class__.__name__}({self.hparams_repr()}, parameters={n_params:,})"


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


# ------------------------------------------------------------------------------- registry

#: Model variant name -> (class, fixed constructor arguments). These are the names of
#: ``rpo train --model`` and of the samplers' ``variant`` setting.
MODEL_VARIANTS: dict[str, tuple[type[PoseCVAE], dict[str, Any]]] = {
    "joint_mask": (GATCVAE, {"variant": "joint_mask"}),
    "joint_trans": (GATCVAE, {"variant": "joint_trans"}),
    "indep_mask": (IndepGATCVAE, {}),
    "pointnet": (PointNetCVAE, {}),
}
MODEL_CLASSES: dict[str, type[PoseCVAE]] = {cls.__name__: cls for cls in (GATCVAE, IndepGATCVAE, PointNetCVAE)}


def build_model(variant: str, n_arms: int, **options: Any) -> PoseCVAE:
    r"""A fresh model of a named variant (see :data:`MODEL_VARIANTS`); ``options`` are
    hyper-parameters of its class (e.g. ``hidden=64``)."""
    if variant not in MODEL_VARIANTS:
        raise ValueError(f"unknown model variant {variant!r}; known: {sorted(MODEL_VARIANTS)}")
    cls, fixed = MODEL_VARIANTS[variant]
    return cls(n_arms=n_arms, **{**options, **fixed})
