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

from typing import Any

# The models live by family (the base class in .cvae, the GAT models in .gat_cvae, PointNet++
# in .pointnet_cvae); every name stays importable from here.
from .cvae import MAX_LOGVAR, POINT_CHANNELS, POSE_CHANNELS, PoseCVAE, normalize_pose  # noqa: F401
from .gat_cvae import DenseGATLayers, GATCVAE, GATDecoder, GATEncoder, IndepGATCVAE  # noqa: F401
from .pointnet_cvae import PointNetBackbone, PointNetCVAE, SetAbstraction  # noqa: F401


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
