"""The depth camera's field of view expressed in the horizontal frame H (Secs. II, V).

A point ^H p is in view of a frame taken at roll phi and pitch theta when its camera
coordinates ^C p = R_Q^C (R_H^Q ^H p - ^Q p_C) lie in front of the camera and project
inside the image, (u, v, 1)^T ~ K ^C p with 0 <= u < width, 0 <= v < height (pixel
centres at integers, edges at -0.5 and width - 0.5). The obstacle map uses it to tell
the particles a frame can contradict from those it cannot see.
"""

from dataclasses import dataclass

import numpy as np

from systems.frames import v_Q_from_v_H


@dataclass(frozen=True)
class CameraView:
    """Intrinsics K (3 x 3) and image size [px], and the camera's pose in Q: R_QC
    (R_C^Q) and ^Q p_C [m] (the fixed mount of Sec. II)."""

    K: np.ndarray
    width: int
    height: int
    R_QC: np.ndarray
    p_QC: np.ndarray

    def project(self, P_H: np.ndarray, phi: float, theta: float):
        """(u, v) [px] and depth ^C z [m] of points P_H (N, 3) in H."""
        P_Q = v_Q_from_v_H(np.asarray(P_H, dtype=float).T, phi, theta)
        P_C = np.asarray(self.R_QC).T @ (P_Q - np.asarray(self.p_QC, dtype=float).reshape(3, 1))
        z = P_C[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = np.asarray(self.K) @ (P_C / z)
        return uvw[0], uvw[1], z

    def contains(self, P_H: np.ndarray, phi: float, theta: float) -> np.ndarray:
        """(N,) True where a point of P_H (N, 3) is in front of the camera and inside the image."""
        u, v, z = self.project(P_H, phi, theta)
        return ((z > 0) & (u >= -0.5) & (u < self.width - 0.5)
                & (v >= -0.5) & (v < self.height - 0.5))
