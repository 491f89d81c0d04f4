"""Rigid registration (Open3D point-to-point ICP)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._open3d import import_open3d
from .pointcloud import _o3d_cloud


@dataclass
class RegistrationResult:
    """``transform`` (4,4) maps source into the target frame; Open3D fitness and inlier RMSE (m)."""

    transform: np.ndarray
    fitness: float
    inlier_rmse: float


def icp(
    source,
    target,
    init=None,
    max_correspondence_distance: float = 0.02,
    max_iterations: int = 60,
) -> RegistrationResult:
    """Point-to-point ICP aligning ``source`` (N, 3) to ``target`` (M, 3, or the result of
    :func:`~rpo_framework.geometry.pointcloud.as_registration_target` when several sources
    go onto one target) from ``init`` (4,4, default I)."""
    o3d = import_open3d()
    reg = o3d.pipelines.registration
    init = np.eye(4) if init is None else np.asarray(init, float)
    res = reg.registration_icp(
        _o3d_cloud(source),
        _o3d_cloud(target),
        max_correspondence_distance,
        init,
        reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(max_iteration=max_iterations),
    )
    return RegistrationResult(np.array(res.transformation, float), float(res.fitness), float(res.inlier_rmse))
