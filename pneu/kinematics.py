"""Closed-form kinematics of the three-axial pyramidal (linear-delta, 3-PUU) manipulator, thesis ch. 4.

Frames and symbols follow the thesis (Figs. 4.1-4.3, Table 4.1), lengths in mm:

- O, the centre of the fixed base triangle A_1 A_2 A_3, z up; the platform hangs below the base.
- a_i = R (cos g_i, sin g_i, 0), the top point A_i of guide i, g_i = 0/120/240 deg.
- b_i = r (cos(g_i + psi), sin(g_i + psi), 0), the platform joint B_i relative to the platform centre P.
- d0_i = (-cos(alpha) cos g_i, -cos(alpha) sin g_i, -sin(alpha)), the unit vector along guide i, pointing
  inward and down (alpha measured from the horizontal base, PLANT.md conventions).
- d_i, the actuator displacement along d0_i from A_i (Eq. 4.2); the piston position is y_i = d_i - d_origin.

Every function accepts one point of shape (3,) or N points of shape (N, 3) and returns the same
shape. Nothing returns NaN silently: a point out of reach raises :class:`Unreachable` naming the first
offending index and its coordinates.
"""

from __future__ import annotations

import math

import numpy as np

from pneu import config as _config


class Unreachable(ValueError):
    """A point (or actuator set) the manipulator cannot reach. ``index`` is the first offender."""

    def __init__(self, message: str, index: int, coords):
        super().__init__(message)
        self.index = index
        self.coords = tuple(float(c) for c in np.atleast_1d(coords))


_BLOCK = 8192  # points per block in the vectorized kernels


def _as_points(x) -> tuple[np.ndarray, bool]:
    arr = np.asarray(x, dtype=float)
    single = arr.ndim == 1
    arr = np.atleast_2d(arr)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"expected shape (3,) or (N, 3), got {np.shape(x)}")
    return arr, single


class DeltaKinematics:
    """Inverse and forward kinematics, Jacobian and reachability for one rig geometry."""

    def __init__(self, base_radius_mm: float, platform_radius_mm: float, rod_length_mm: float,
                 guide_angle_deg: float, platform_offset_deg: float, azimuths_deg=(0.0, 120.0, 240.0),
                 stroke_origin_mm: float = -250.0, stroke_mm: float = 500.0,
                 min_rod_guide_cos: float = 0.10, min_rod_frame_det: float = 0.05):
        self.base_radius_mm = float(base_radius_mm)
        self.platform_radius_mm = float(platform_radius_mm)
        self.rod_length_mm = float(rod_length_mm)
        self.guide_angle_deg = float(guide_angle_deg)
        self.platform_offset_deg = float(platform_offset_deg)
        self.stroke_origin_mm = float(stroke_origin_mm)
        self.stroke_mm = float(stroke_mm)
        self.min_rod_guide_cos = float(min_rod_guide_cos)
        self.min_rod_frame_det = float(min_rod_frame_det)
        g = np.radians(np.asarray(azimuths_deg, dtype=float))
        beta = g + math.radians(self.platform_offset_deg)
        alpha = math.radians(self.guide_angle_deg)
        self.a = self.base_radius_mm * np.stack([np.cos(g), np.sin(g), np.zeros(3)], axis=1)
        self.b = self.platform_radius_mm * np.stack([np.cos(beta), np.sin(beta), np.zeros(3)], axis=1)
        self.d0 = np.stack([-math.cos(alpha) * np.cos(g), -math.cos(alpha) * np.sin(g),
                            -math.sin(alpha) * np.ones(3)], axis=1)
        # b_i - a_i appears in every L_i (Eq. 4.3); keep it per component for the vectorized paths.
        self._ba = self.b - self.a
        self.d_min_mm = self.stroke_origin_mm
        self.d_max_mm = self.stroke_origin_mm + self.stroke_mm

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_config(cls, cfg=None) -> "DeltaKinematics":
        cfg = cfg or _config.default()
        g, c = cfg.geometry, cfg.cylinders
        return cls(g.base_radius_mm, g.platform_radius_mm, g.rod_length_mm, g.guide_angle_deg,
                   g.platform_offset_deg, g.azimuths_deg, c.stroke_origin_mm, c.stroke_mm,
                   g.min_rod_guide_cos, g.min_rod_frame_det)

    @classmethod
    def default(cls) -> "DeltaKinematics":
        """The thesis geometry (Table 4.1) with the default 500 mm stroke centred on A_i's d = 0."""
        return cls(734.0, 61.0, 746.0, 38.0, 15.68)

    # ------------------------------------------------------------------ piston mapping
    def piston_from_d(self, d_mm):
        """y_i = d_i - d_origin: encoder position along the stroke, 0 at the upper end."""
        return np.asarray(d_mm, dtype=float) - self.stroke_origin_mm

    def d_from_piston(self, y_mm):
        return np.asarray(y_mm, dtype=float) + self.stroke_origin_mm

    # ------------------------------------------------------------------ inverse kinematics
    def _inverse_raw(self, p: np.ndarray):
        """Eq. 4.6 per limb; returns d (N,3), the discriminant (N,3), s.d0/l (N,3) and det[s_1 s_2 s_3]/l^3 (N,).

        Long inputs are processed in cache-sized blocks: the chain of elementwise operations then stays
        in L2 instead of streaming ~30 temporaries of N doubles through memory (about 2x faster).
        """
        n = p.shape[0]
        d = np.empty((n, 3))
        disc = np.empty((n, 3))
        cosg = np.empty((n, 3))
        det = np.empty(n)
        for lo in range(0, n, _BLOCK):
            hi = min(n, lo + _BLOCK)
            self._inverse_block(p[lo:hi], d[lo:hi], disc[lo:hi], cosg[lo:hi], det[lo:hi])
        return d, disc, cosg, det

    def _inverse_block(self, p, d, disc, cosg, det):
        px, py, pz = p[:, 0], p[:, 1], p[:, 2]
        l2 = self.rod_length_mm ** 2
        inv_l = 1.0 / self.rod_length_mm
        rods = []
        for i in range(3):
            lx = px + self._ba[i, 0]  # L_i = p + b_i - a_i (Eq. 4.3); a_i and b_i lie in z = 0, so L_iz = p_z
            ly = py + self._ba[i, 1]
            u0, u1, u2 = self.d0[i]
            dl = u0 * lx
            dl += u1 * ly
            dl += u2 * pz
            di = dl * dl  # (d0.L)^2 - L.L + l^2 (Eq. 4.5)
            di -= lx * lx
            di -= ly * ly
            di -= pz * pz
            di += l2
            disc[:, i] = di
            np.maximum(di, 0.0, out=di)
            root = np.sqrt(di, out=di)
            d[:, i] = dl - root  # negative root, Eq. 4.6: actuators inclined inward from top to bottom
            # s_i . d0_i = d0.L - d_i = root, so the rod/guide cosine costs one multiply
            cosg[:, i] = root * inv_l
            dd = d[:, i]
            rods.append((lx - dd * u0, ly - dd * u1, pz - dd * u2))
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = rods
        # det[s_1 s_2 s_3] / l^3: zero when the rods span no volume (J loses rank, the direct singularity);
        # its sign tells the assembly mode, and only the mode with the platform below the rod spheres'
        # common plane is the one Eq. 4.15 (negative root) returns.
        det[:] = (ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)) * inv_l ** 3

    def inverse(self, p_mm, check: bool = True):
        """Actuator displacements d (mm) for platform positions p (mm), Eq. 4.6."""
        p, single = _as_points(p_mm)
        d, disc, cosg, det = self._inverse_raw(p)
        if check:
            self._check_inverse(p, d, disc, cosg, det)
        return d[0] if single else d

    def inverse_pistons(self, p_mm, check: bool = True):
        """Piston positions y (mm) for platform positions p (mm)."""
        return self.piston_from_d(self.inverse(p_mm, check=check))

    def _singular(self, cosg, det):
        # det must be clearly negative: near zero is singular, positive is the other assembly mode
        return (cosg < self.min_rod_guide_cos).any(axis=1) | (det > -self.min_rod_frame_det)

    def _check_inverse(self, p, d, disc, cosg, det):
        finite = np.isfinite(p).all(axis=1)
        bad_nan = ~finite
        bad_disc = finite & (disc < 0.0).any(axis=1)
        bad_sing = finite & ~bad_disc & self._singular(cosg, det)
        bad_stroke = finite & ~bad_disc & ((d < self.d_min_mm - 1e-9) | (d > self.d_max_mm + 1e-9)).any(axis=1)
        bad = bad_nan | bad_disc | bad_sing | bad_stroke
        if not bad.any():
            return
        k = int(np.argmax(bad))
        xyz = ", ".join(f"{v:.4f}" for v in p[k])
        if bad_nan[k]:
            why = "coordinates are not finite"
        elif bad_disc[k]:
            why = "no real solution (rod too short to reach)"
        elif bad_sing[k]:
            why = (f"near-singular pose (rod/guide cosine {cosg[k].min():.3f}, "
                   f"rod frame determinant {det[k]:.3f})")
        else:
            dd = d[k]
            why = (f"actuator stroke exceeded (d = {dd[0]:.2f}, {dd[1]:.2f}, {dd[2]:.2f} mm; "
                   f"allowed [{self.d_min_mm:g}, {self.d_max_mm:g}])")
        raise Unreachable(f"point {k} ({xyz}) mm is unreachable: {why}", k, p[k])

    # ------------------------------------------------------------------ forward kinematics
    def forward(self, d_mm, check: bool = True):
        """Platform positions p (mm) for actuator displacements d (mm): Eqs. 4.7-4.15."""
        d, single = _as_points(d_mm)
        if check:
            finite = np.isfinite(d).all(axis=1)
            out = ~finite | ((d < self.d_min_mm - 1e-9) | (d > self.d_max_mm + 1e-9)).any(axis=1)
            if out.any():
                k = int(np.argmax(out))
                vals = ", ".join(f"{v:.4f}" for v in d[k])
                raise Unreachable(f"actuator set {k} (d = {vals}) mm is outside the stroke "
                                  f"[{self.d_min_mm:g}, {self.d_max_mm:g}]", k, d[k])
        n = d.shape[0]
        p = np.empty_like(d)
        bad = np.empty(n, dtype=bool)
        for lo in range(0, n, _BLOCK):
            hi = min(n, lo + _BLOCK)
            self._forward_block(d[lo:hi], p[lo:hi], bad[lo:hi])
        if check and bad.any():
            k = int(np.argmax(bad))
            vals = ", ".join(f"{v:.4f}" for v in d[k])
            raise Unreachable(f"actuator set {k} (d = {vals}) mm has no assembly (the three rod spheres do not meet)",
                              k, d[k])
        return p[0] if single else p

    def _forward_block(self, d, p, bad):
        # e_i = a_i + d_i d0_i - b_i (Eq. 4.7), per component
        c = self.a - self.b
        ex = [c[i, 0] + d[:, i] * self.d0[i, 0] for i in range(3)]
        ey = [c[i, 1] + d[:, i] * self.d0[i, 1] for i in range(3)]
        ez = [d[:, i] * self.d0[i, 2] for i in range(3)]  # a_i, b_i lie in z = 0
        ee = [ex[i] * ex[i] + ey[i] * ey[i] + ez[i] * ez[i] for i in range(3)]
        d2 = 0.5 * (ee[1] - ee[0])  # delta_2, delta_3 (Eqs. 4.9, 4.10)
        d3 = 0.5 * (ee[2] - ee[0])
        x21, y21, z21 = ex[1] - ex[0], ey[1] - ey[0], ez[1] - ez[0]
        x31, y31, z31 = ex[2] - ex[0], ey[2] - ey[0], ez[2] - ez[0]
        s = x21 * y31 - x31 * y21
        tiny = np.abs(s) < 1e-9 * (self.base_radius_mm ** 2)
        inv_s = 1.0 / np.where(tiny, 1.0, s)
        k1 = (d2 * y31 - d3 * y21) * inv_s  # k_j = S_j / S (Eqs. 4.11, 4.12)
        k2 = (z31 * y21 - z21 * y31) * inv_s
        k3 = (d3 * x21 - d2 * x31) * inv_s
        k4 = (z21 * x31 - z31 * x21) * inv_s
        t1 = k2 * k2 + k4 * k4 + 1.0  # Eq. 4.13
        k1e = k1 - ex[0]
        k3e = k3 - ey[0]
        t2 = k1e * k2 + k3e * k4 - ez[0]
        t3 = k1e * k1e + k3e * k3e + ez[0] * ez[0] - self.rod_length_mm ** 2
        disc = t2 * t2 - t1 * t3
        bad[:] = tiny | (disc < 0.0)
        np.maximum(disc, 0.0, out=disc)
        pz = (-t2 - np.sqrt(disc)) / t1  # negative root of Eq. 4.14: the platform below the actuators
        p[:, 0] = k1 + k2 * pz  # Eq. 4.15
        p[:, 1] = k3 + k4 * pz
        p[:, 2] = pz

    def forward_pistons(self, y_mm, check: bool = True):
        return self.forward(self.d_from_piston(y_mm), check=check)

    # ------------------------------------------------------------------ differential kinematics
    def rod_vectors(self, p_mm, d_mm=None):
        """s_i = L_i - d_i d0_i (mm), the rod from slider C_i to platform joint B_i; shape (N,3,3)."""
        p, single = _as_points(p_mm)
        d = self.inverse(p, check=False) if d_mm is None else np.atleast_2d(np.asarray(d_mm, dtype=float))
        s = p[:, None, :] + self._ba[None, :, :] - d[:, :, None] * self.d0[None, :, :]
        return s[0] if single else s

    def jacobian(self, p_mm):
        """J(p) with dq = J dp; row i = s_i^T / (s_i . d0_i) (differentiated vector loop, Eq. 4.2)."""
        p, single = _as_points(p_mm)
        s = self.rod_vectors(p)
        sd = np.einsum("nij,ij->ni", s, self.d0)
        jac = s / sd[:, :, None]
        return jac[0] if single else jac

    def jacobian_dot(self, p_mm, pdot_mm_s):
        """dJ/dt along (p, p'); J' row i = s_i'^T/(s.u) - s_i^T (s_i'.u)/(s.u)^2, s_i' = p' - q_i' u_i."""
        p, single = _as_points(p_mm)
        v, _ = _as_points(pdot_mm_s)
        s = self.rod_vectors(p)
        sd = np.einsum("nij,ij->ni", s, self.d0)
        jac = s / sd[:, :, None]
        qd = np.einsum("nij,nj->ni", jac, v)
        sdot = v[:, None, :] - qd[:, :, None] * self.d0[None, :, :]
        sdu = np.einsum("nij,ij->ni", sdot, self.d0)
        jd = sdot / sd[:, :, None] - s * (sdu / sd ** 2)[:, :, None]
        return jd[0] if single else jd

    def joint_velocity(self, p_mm, pdot_mm_s):
        """q' = J(p) p' (mm/s)."""
        jac = self.jacobian(p_mm)
        return np.einsum("...ij,...j->...i", jac, np.asarray(pdot_mm_s, dtype=float))

    def task_velocity(self, p_mm, qdot_mm_s):
        """p' = J(p)^-1 q' (mm/s)."""
        jac = self.jacobian(p_mm)
        return np.linalg.solve(jac, np.asarray(qdot_mm_s, dtype=float)[..., None])[..., 0]

    # ------------------------------------------------------------------ workspace
    def reachable(self, p_mm) -> np.ndarray:
        """Boolean mask: inside the stroke, real solution, away from singularities."""
        p, single = _as_points(p_mm)
        d, disc, cosg, det = self._inverse_raw(p)
        ok = (np.isfinite(p).all(axis=1) & (disc >= 0).all(axis=1) & ~self._singular(cosg, det)
              & (d >= self.d_min_mm).all(axis=1) & (d <= self.d_max_mm).all(axis=1))
        return bool(ok[0]) if single else ok

    def check_reachable(self, p_mm) -> None:
        """Raise :class:`Unreachable` for the first point out of reach."""
        self.inverse(p_mm, check=True)

    def workspace_z_range(self, x_mm: float = 0.0, y_mm: float = 0.0, step_mm: float = 0.5):
        """(z_min, z_max) reachable on the vertical line through (x, y), or None."""
        z = np.arange(-1500.0, 0.0, step_mm)
        pts = np.stack([np.full_like(z, x_mm), np.full_like(z, y_mm), z], axis=1)
        ok = self.reachable(pts)
        if not ok.any():
            return None
        return float(z[ok].min()), float(z[ok].max())
