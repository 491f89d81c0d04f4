"""The robot's kinematics: arm models, IK, Jacobians and manipulability (no simulator).

* :mod:`.chain` — :class:`ArmChain`, an arm as the robot description's kinematic chain:
  batched FK, Jacobians and damped-least-squares IK with its restart-seed library, the
  loop compiled with numba in :mod:`.kernel` (:func:`arm_chain`: one per arm and process);
* :mod:`.chain_kinematics` — :class:`ChainKinematics`, the IK half of a
  :class:`~rpo_framework.interfaces.Robot` built on the two arm chains (the shipped
  backends' robots derive from it);
* :mod:`.model` — :class:`ArmModel`, an arm identified from any robot's forward kinematics
  (product of exponentials): FeasibleMotion's seed library for global IK, the ranking of IK
  solutions and batched manipulability (:func:`arm_model` caches them);
* :mod:`.ik` — global IK (:func:`ik_candidates`, :func:`solve_ik`) and the robot's local
  IK (:func:`local_ik`);
* :mod:`.jacobian` — :func:`manipulability`, :func:`numerical_jacobian`.

Two arm models remain on purpose: :class:`ArmChain` is read from the project's URDF and
is what the shipped robots solve IK with; :class:`ArmModel` needs nothing but ``fk`` and
so serves any robot. Their seed libraries (6,000 draws kept over the table, and 4,096
draws within 95 % of the joint ranges) seed different searches; using one for both
changes which IK branches are found, and so which samples FeasibleMotion accepts.
"""

from .chain import ArmChain, arm_chain, batched_dls
from .chain_kinematics import IK_TOL_DEG, IK_TOL_M, ChainKinematics
from .ik import N_LIBRARY_SEEDS, ik_candidates, local_ik, solve_ik
from .jacobian import manipulability, manipulability_batch, numerical_jacobian
from .model import LIMIT_SAFETY, ArmModel, arm_model

__all__ = [
    "ArmChain",
    "ArmModel",
    "ChainKinematics",
    "IK_TOL_DEG",
    "IK_TOL_M",
    "LIMIT_SAFETY",
    "N_LIBRARY_SEEDS",
    "arm_chain",
    "arm_model",
    "batched_dls",
    "ik_candidates",
    "local_ik",
    "manipulability",
    "manipulability_batch",
    "numerical_jacobian",
    "solve_ik",
]
