r"""The base class of the skill CVAEs, :class:`PoseCVAE`, and what every model shares:
the channel constants, quaternion normalisation of predicted poses and the plain MLP.

The model families build on it in :mod:`.gat_cvae` and :mod:`.pointnet_cvae`;
:mod:`rpo_framework.learning.models` states the conventions and names the variants.
"""

from __future__ import annotations

import abc
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.nn import MLP
from torch_geometric.nn.inits import reset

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
