"""The actor body model (paper §5; docs/body.md): the ``suitcap.actor-model`` file, skinning, a reference pose fit,
the initial model built from anny, registration of measured points to anny (:mod:`.register`), the completed
rest mesh (:mod:`.rest_mesh`) and the ``suitcap body`` command (:mod:`.run`, :mod:`.cli`).

The C++ module ``modules/body`` (skinning, Ceres pose fit, cotangent Laplacian, CGAL geodesics, CHOLMOD hole
filling) and the ``lbs`` / ``laplacian`` inpainter plugins read the same file.
"""

from .anny_init import (
    JOINT_SETS,
    JOINTS_16,
    JOINTS_16_THREE_SPINE,
    JOINTS_18_TWIST,
    bone_groups,
    model_from_anny,
    model_from_corners,
)
from .model import (
    ActorModel,
    ActorModelError,
    PoseFit,
    fit_pose,
    inverse_skin,
    read_model,
    rigid_start_pose,
    rotvec_to_matrix,
    skin,
    skin_jacobian,
    write_model,
)

__all__ = [
    "JOINTS_16",
    "JOINTS_16_THREE_SPINE",
    "JOINTS_18_TWIST",
    "JOINT_SETS",
    "ActorModel",
    "ActorModelError",
    "PoseFit",
    "bone_groups",
    "fit_pose",
    "inverse_skin",
    "model_from_anny",
    "model_from_corners",
    "read_model",
    "rigid_start_pose",
    "rotvec_to_matrix",
    "skin",
    "skin_jacobian",
    "write_model",
]
