r"""The CVAE training loss (paper, appendix "Training Data Generation and Training Details").

The negative ELBO is split into named terms:

* ``T_o_pos``, ``T_pc_pos``: mean squared error of the positions (metres²);
* ``T_o_ori``, ``T_pc_ori``: the geodesic quaternion loss
  :math:`1 - \langle q, \hat{q} \rangle^2` (sign invariant, 0 for equal rotations);
* ``mask``: binary cross-entropy of the per-point mask logits (mask variants only);
* ``kl``: :math:`D_{KL}(q(\mathbf{z} \mid X, \mathbf{y}) \,\|\, \mathcal{N}(\mathbf{0},
  \mathbf{I}))`, summed over latent dimensions and averaged over the batch.

A model making :math:`P` contact predictions (one per point for the GAT models) has each
of them compared with the single ground-truth contact pose and the terms averaged.
``total`` is the weighted sum (:class:`LossWeights`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Mapping

import torch.nn.functional as F
from torch import Tensor


@dataclass(frozen=True)
class LossWeights:
    r"""Weights of the loss terms.

    Positions are in metres, so their squared errors are small next to the orientation
    term (1 cm of error is :math:`10^{-4}`, 10° is :math:`7.6 \cdot 10^{-3}`); the default
    position weight of 100 puts 1 cm on the scale of about 6°. The KL weight is below 1
    (a :math:`\beta`-VAE) so the reconstruction terms dominate while the posterior stays
    close to the prior the sampler draws from.

    Args:
        position (float, optional): Weight of ``T_o_pos`` and ``T_pc_pos``.
            (default: :obj:`100.0`)
        orientation (float, optional): Weight of ``T_o_ori`` and ``T_pc_ori``.
            (default: :obj:`1.0`)
        mask (float, optional): Weight of ``mask``. (default: :obj:`1.0`)
        kl (float, optional): Weight of ``kl``. (default: :obj:`0.01`)
        subgoal (float, optional): Extra factor on both ``T_o`` terms. (default: :obj:`1.0`)
        contact (float, optional): Extra factor on both ``T_pc`` terms. (default: :obj:`1.0`)
    """

    position: float = 100.0
    orientation: float = 1.0
    mask: float = 1.0
    kl: float = 0.01
    subgoal: float = 1.0
    contact: float = 1.0

    @classmethod
    def from_dict(cls, values: Mapping[str, Any] | None) -> "LossWeights":
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown loss weights {sorted(unknown)}; known: {sorted(known)}")
        return cls(**{k: float(v) for k, v in values.items()})

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def orientation_loss(q_pred: Tensor, q_true: Tensor) -> Tensor:
    r""":math:`1 - \langle \hat{q}, q \rangle^2` per quaternion pair :math:`(\ldots, 4)` ->
    :math:`(\ldots)`; both must be unit quaternions."""
    return 1.0 - (q_pred * q_true).sum(dim=-1).pow(2)


def kl_divergence(mu: Tensor, logvar: Tensor) -> Tensor:
    r""":math:`D_{KL}(\mathcal{N}(\mu, \sigma^2) \,\|\, \mathcal{N}(0, I))` summed over the
    latent dimensions and averaged over the batch :math:`(B, L)`."""
    return (-0.5 * (1.0 + logvar - mu.pow(2) - logvar.exp()).sum(dim=-1)).mean()


def cvae_loss(out: Mapping[str, Tensor], target: Mapping[str, Tensor],
              weights: LossWeights | None = None) -> dict[str, Tensor]:
    r"""The named loss terms and their weighted ``total``.

    Args:
        out (dict): A model's :meth:`~rpo_framework.learning.models.PoseCVAE.forward`
            output: ``T_o`` :math:`(B, 7)`, ``T_pc`` :math:`(B, P, A, 7)`, optionally
            ``mask_logits`` :math:`(B, N)`, ``mu`` and ``logvar`` :math:`(B, L)`.
        target (dict): Ground truth ``T_o`` :math:`(B, 7)`, ``T_pc`` :math:`(B, A, 7)` and
            ``mask`` :math:`(B, N)` (used when the model predicts a mask).
        weights (LossWeights, optional): Term weights. (default: :obj:`LossWeights()`)

    Returns:
        dict: scalar tensors ``T_o_pos``, ``T_o_ori``, ``T_pc_pos``, ``T_pc_ori``,
        (``mask``), ``kl`` and ``total``.
    """
    w = weights or LossWeights()
    T_o, T_o_true = out["T_o"], target["T_o"]
    T_pc = out["T_pc"]
    T_pc_true = target["T_pc"].reshape(T_pc.size(0), 1, T_pc.size(2), 7).expand_as(T_pc)
    terms: dict[str, Tensor] = {
        "T_o_pos": F.mse_loss(T_o[..., :3], T_o_true[..., :3]),
        "T_o_ori": orientation_loss(T_o[..., 3:], T_o_true[..., 3:]).mean(),
        "T_pc_pos": F.mse_loss(T_pc[..., :3], T_pc_true[..., :3]),
        "T_pc_ori": orientation_loss(T_pc[..., 3:], T_pc_true[..., 3:]).mean(),
    }
    if "mask_logits" in out:
        terms["mask"] = F.binary_cross_entropy_with_logits(out["mask_logits"], target["mask"].to(out["mask_logits"].dtype))
    terms["kl"] = kl_divergence(out["mu"], out["logvar"])
    total = (w.subgoal * (w.position * terms["T_o_pos"] + w.orientation * terms["T_o_ori"])
             + w.contact * (w.position * terms["T_pc_pos"] + w.orientation * terms["T_pc_ori"])
             + w.kl * terms["kl"])
    if "mask" in terms:
        total = total + w.mask * terms["mask"]
    terms["total"] = total
    return terms
