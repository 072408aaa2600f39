"""Gradients of composite DVR (issue #24): w.r.t. the transfer function's control points, the
voxel values and the camera pose, by a hand-written adjoint kernel (docs/drr.md, "Composite DVR").
"""

from .backward import WRT, check_settings, composite_backward
from .pose import move_camera, rotation_vector_matrix
from .transfer_grad import control_point_gradient, hat_basis, with_values

__all__ = ["WRT", "check_settings", "composite_backward", "control_point_gradient", "hat_basis", "move_camera",
           "rotation_vector_matrix", "with_values"]
