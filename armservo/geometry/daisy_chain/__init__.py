"""Daisy-chained homographies of Chapter 4 (Sections 4.3 and 4.4).

Frames (Table 4-1): a moving camera I, a fixed reference camera I_R, the reference
patch pi* (frame F*, fixed), the controlled patch pi (frame F) and the desired patch
pi_d (frame F_d, recorded beforehand by I_R). The patches share their feature points
``s_i`` (``s_1i = s_2i``, the assumption of Section 4.3), in the z = 0 plane of their
frame.

Every tick, camera I sees pi and pi*; I_R saw pi* (its image ``p_ri*`` is constant).
From pixels alone:

- (4-38) ``G_r``: pi* in I -> pi* in I_R, gives ``R_r`` (I to I_R), ``x_hr``, ``n*``
  (normal of pi* in I) and ``alpha_ri = z_i*/z_ri*``. The two cameras have their own
  intrinsics, ``G_r = A2 H_r A1^-1``;
- (4-35) ``G``: pi* -> pi, both in I, gives ``R_bar = R R*^T``, ``x_h`` and
  ``alpha_i = z_i*/z_i``;
- (4-36) ``G_n``: pi -> pi* in I (``G_n ~ G^-1``), gives ``R_n = R* R^T`` and the normal
  ``n`` of pi in I;
- with the known ``R_r*`` (F* to I_R): ``R* = R_r^T R_r*`` (4-13), ``R = R_bar R*``,
  ``R' = R_r* R*^T R`` (4-1), and ``m_i'`` (pi in I_R) by (4-39), (4-40).

(4-37) ``G_rd`` (pi* -> pi_d in I_R) is handled by :func:`desired_reconstructor` with
the existing :class:`~armservo.geometry.homography.EuclideanReconstructor`.

Modules:

- :mod:`~armservo.geometry.daisy_chain.homographies`: (4-35)-(4-38) and their
  decomposition on a known normal;
- :mod:`~armservo.geometry.daisy_chain.kernels`: the compiled chain
  (:func:`daisy_chain_4_38`, :func:`daisy_chain_4_39`, :func:`desired_depth_ratios_4_37`)
  that the reconstructor and the compiled tick of Chapter 4 share;
- :mod:`~armservo.geometry.daisy_chain.reconstruction`: (4-39), (4-40) and
  :class:`DaisyChainReconstructor`;
- :mod:`~armservo.geometry.daisy_chain.quaternion_441`: the quaternion convention of (4-41).
"""

from armservo.geometry.daisy_chain.homographies import (
    decompose_with_normal,
    depths_from_known_patch,
    normalized_homography,
    reference_normal,
    scaled_homography,
)
from armservo.geometry.daisy_chain.kernels import (
    daisy_chain_4_38,
    daisy_chain_4_39,
    desired_depth_ratios_4_37,
    m_prime_4_39,
    raise_chain,
    raise_desired,
)
from armservo.geometry.daisy_chain.quaternion_441 import (
    quaternion_4_41,
    quaternion_441_from_rotation,
    rotation_from_quaternion_441,
)
from armservo.geometry.daisy_chain.reconstruction import (
    DaisyChainReconstruction,
    DaisyChainReconstructor,
    desired_reconstructor,
    desired_rotation_map_441,
    reconstruct_m_prime,
)

__all__ = [
    "rotation_from_quaternion_441",
    "quaternion_441_from_rotation",
    "normalized_homography",
    "reference_normal",
    "reconstruct_m_prime",
    "decompose_with_normal",
    "depths_from_known_patch",
    "DaisyChainReconstruction",
    "DaisyChainReconstructor",
    "desired_reconstructor",
    "desired_rotation_map_441",
    "scaled_homography",
    "quaternion_4_41",
    "m_prime_4_39",
    "daisy_chain_4_38",
    "daisy_chain_4_39",
    "desired_depth_ratios_4_37",
    "raise_chain",
    "raise_desired",
]
