"""Geometry: SE(3) helpers, point clouds, registration.

Poses are 4x4 float64 arrays; 7-vectors are ``(x, y, z, qx, qy, qz, qw)`` (xyzw), and
:mod:`.se3` is the one place that converts between the two.
"""

from ._open3d import import_open3d
from .pointcloud import (
    Plane,
    as_registration_target,
    box_surface_points,
    centered_features,
    downsample_uniform,
    estimate_normals,
    nearest_along_ray,
    opposite_plane,
    oriented_bounding_box,
    segment_planes,
)
from .registration import RegistrationResult, icp
from .se3 import (
    FACE_DOWN_RPY,
    compose,
    from_pose7,
    geodesic_angle,
    invert,
    make_transform,
    matrix_to_quat,
    matrix_to_rpy,
    pose_error,
    project_se2,
    quat_to_matrix,
    random_rotation,
    rotation_about,
    rotation_between,
    rpy_to_matrix,
    se2_transform,
    slerp_rotations,
    to_pose7,
    transform_points,
    transform_vectors,
)

__all__ = [
    "FACE_DOWN_RPY",
    "Plane",
    "RegistrationResult",
    "box_surface_points",
    "centered_features",
    "compose",
    "downsample_uniform",
    "estimate_normals",
    "from_pose7",
    "geodesic_angle",
    "icp",
    "as_registration_target",
    "import_open3d",
    "invert",
    "make_transform",
    "matrix_to_quat",
    "matrix_to_rpy",
    "nearest_along_ray",
    "opposite_plane",
    "oriented_bounding_box",
    "pose_error",
    "project_se2",
    "quat_to_matrix",
    "random_rotation",
    "rotation_about",
    "rotation_between",
    "rpy_to_matrix",
    "se2_transform",
    "slerp_rotations",
    "segment_planes",
    "to_pose7",
    "transform_points",
    "transform_vectors",
]
