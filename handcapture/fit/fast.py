"""The `fast` fitting method: the paper's model, constraints and springs, solved by damped least squares.

Same problem as Lee & Kunii's Algorithm Fitting-hand (the 27-DOF hand of Figure 3 under constraints
1-5 and the thumb couplings, each characteristic point pulled to its goal by a virtual spring of
weight w: wrist 10, middle tip 3, the rest 1), solved to a tight optimum of the weighted squared
spring lengths  sum_k w_k |x_k - g_k|^2  by a bounded Levenberg-Marquardt iteration over all frames
at once (numpy, per-frame damping and convergence).

Reduced parameters (20; the constraints are built in, not penalised):

=====  ==========================================================================================
0-2    wrist joint position p, world mm
3-5    a rotation increment of the world-from-hand rotation R (R <- Exp(w) R; R itself is state)
6-16   fingers: index MP.x, u, PIP; middle MP.x, PIP (Postulate 2 / constraint 4: no abduction);
       ring and little MP.x, u, PIP.  MP.z = k(MP.x) * u with u inside the static MP.z range and
       k = 1 - MP.x / smax(MP.x) (constraint 5), DIP = ratio * PIP (constraint 2, Postulate 1).
17-19  thumb W1.x, W1.z, DIP.x; MP.x = 2 (W1.x - 30), MP.y = 1.4 W1.z (hard couplings)
20-21  thumb MP.x, MP.y, only when the table's thumb mode is "soft" (a prior) or "off"
=====  ==========================================================================================

Box bounds come from the table's effective ranges (`pip_range`, `thumb_w1_range`).  Each step
holds the parameters on a bound that the step would push out, and moves the MP flexions of a
constraint-3 pair on its limit as one variable (exact elimination); a projection after the step
(`constraints.project_c3`, the table's own) keeps the rest exact.  Radians inside, degrees out.

Starts (analytic where the paper is): the wrist, middle tip and little MP goals fix the palm
(Postulates 2-4, Figure 7: finger III is planar, so its plane and the little MP's distance from it
fix the palm's roll; of the two mirror solutions the one whose fingers reach their goals is kept,
and where that is unclear palms rolled about the wrist-middle tip axis are tried too), then each
finger's planar 2-link IK (DIP tied to PIP) for MP.x and PIP with its abduction from the tip's
direction, and the thumb from a grid of its reachable tips refined alone.  All starts of all frames
go through one batched LM; each frame keeps its lowest cost.

Twin solutions.  The seven points do not always fix the angles: a tip marker 5 mm dorsal of the
bone is reached by two (MP, PIP) pairs when the finger is nearly straight (PIP below ~13-15 deg),
and the thumb tip is often reached by two thumb configurations.  Both are exact fits; the start
prefers the one nearer a reference (the 'open' pose in batch, the previous frame in FastFitter).
Both branches are also tried where noise makes a straight finger read as bent (see
`_Model._pip_from_distance`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from ..errors import InputError
from ..hand import constraints as C
from ..hand.constraints import ConstraintTable, default_table
from ..hand.model import (
    ANGLE_INDEX,
    FINGERS,
    N_ANGLES,
    POINT_INDEX,
    POINT_NAMES,
    Pose,
    Subject,
    euler_from_matrix,
    euler_matrix,
    rotvec_from_matrix,
    rotvec_matrix,
)
from .common import MIN_GOALS, goal_weights

_RAD = math.pi / 180.0
_DEG = 180.0 / math.pi
_NP = len(POINT_NAMES)
_W, _THUMB, _MID, _LMP = (POINT_INDEX[n] for n in ("wrist", "thumb_tip", "middle_tip", "little_mp"))
_TIPS = np.array([POINT_INDEX[f"{f}_tip"] for f in FINGERS])  # (4,) rows of the finger tips

# Column of each parameter in the full vector (see the module docstring).
_P, _ROT = slice(0, 3), slice(3, 6)
_F_MP = np.array([6, 9, 11, 14])  # MP.x of index, middle, ring, little
_F_U = np.array([7, -1, 12, 15])  # abduction fraction u (middle: none)
_F_PIP = np.array([8, 10, 13, 16])
_T0 = 17  # thumb W1.x, W1.z, DIP.x (then MP.x, MP.y when not hard)
_ABD = np.array([0, 2, 3])  # fingers that have u (index, ring, little)

_OPTIONS = ("max_iterations", "tolerance")
#: LM iteration limit.  On triangulated (noisy) takes the median frame converges in ~24 iterations
#: and frames still creeping at 40 gain < 1e-7 in ER by going on, while a batch's slowest frames set
#: its cost (docs/bench/fit.md): 40 keeps the chunked tracker's fit ~2x faster than 100.
MAX_ITERATIONS = 40


@dataclasses.dataclass
class _State:
    """F candidate solutions: p (F, 3) mm, R (F, 3, 3) world-from-hand, x (F, n) parameters.

    x[:, 0:6] is always 0 (position and rotation live in p and R); x[:, 6:] are joint parameters.
    """

    p: np.ndarray
    R: np.ndarray
    x: np.ndarray

    def __len__(self) -> int:
        return len(self.p)

    def take(self, idx) -> _State:
        return _State(self.p[idx], self.R[idx], self.x[idx])

    def put(self, idx, other: _State) -> None:
        self.p[idx], self.R[idx], self.x[idx] = other.p, other.R, other.x

    def copy(self) -> _State:
        return _State(self.p.copy(), self.R.copy(), self.x.copy())

    @staticmethod
    def concat(states: list[_State]) -> _State:
        return _State(*(np.concatenate([getattr(s, k) for s in states]) for k in ("p", "R", "x")))


def _skew_neg(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) matrices of w -> w x v (= -[v]x), the rotation-increment Jacobian."""
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = v[..., 2], -v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = -v[..., 2], v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = v[..., 1], -v[..., 0]
    return out


def _orthonormal(m: np.ndarray) -> np.ndarray:
    """Nearest rotations to (F, 3, 3) matrices (removes drift from composed increments)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    return u @ vt


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) arrays (np.cross's axis handling costs more than the product)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _spd_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve (F, n, n) symmetric positive definite systems for (F, n) right-hand sides.

    Cholesky plus substitution vectorised over F: numpy's batched `solve` lets OpenBLAS wake its
    threads for every tiny matrix (5x slower for 1,000 20 x 20 systems, 2 ms for two under load);
    3 x 3 systems use the adjugate.
    """
    n = a.shape[-1]
    if n == 3:
        c0, c1, c2 = a[:, :, 0], a[:, :, 1], a[:, :, 2]
        x12, x20, x01 = _cross(c1, c2), _cross(c2, c0), _cross(c0, c1)
        det = (c0 * x12).sum(1)
        return np.stack([(b * x12).sum(1), (b * x20).sum(1), (b * x01).sum(1)], -1) / det[:, None]
    try:
        low = np.linalg.cholesky(a)
    except np.linalg.LinAlgError:  # not positive definite by round-off: a general solve
        return np.linalg.solve(a, b[..., None])[..., 0]
    d = np.diagonal(low, axis1=1, axis2=2)
    y = np.empty_like(b)
    for i in range(n):
        y[:, i] = (b[:, i] - np.einsum("fj,fj->f", low[:, i, :i], y[:, :i])) / d[:, i]
    x = np.empty_like(b)
    for i in range(n - 1, -1, -1):
        x[:, i] = (y[:, i] - np.einsum("fj,fj->f", low[:, i + 1 :, i], x[:, i + 1 :])) / d[:, i]
    return x


class _Model:
    """The subject's hand as the reduced model: constants, bounds, points and their Jacobian."""

    def __init__(self, subject: Subject, table: ConstraintTable, weights: dict | None) -> None:
        t = table
        self.subject, self.table = subject, t
        self.mirror = np.array([subject.mirror, 1.0, 1.0])
        for k, v in (weights or {}).items():
            if k not in POINT_NAMES or not (isinstance(v, int | float) and 0 <= v < math.inf):
                raise InputError(f"spring weight {k}={v!r}: a point name and a number >= 0")
        self.sw = np.sqrt(goal_weights(weights))  # (7,) sqrt of the spring weights
        off = {
            n: np.asarray(subject.marker_offsets.get(n, (0.0, 0.0, 0.0)), dtype=float)
            for n in POINT_NAMES
        }
        # Right-hand model coordinates in the hand frame H (world = p + R M q).
        self.q_wrist = off["wrist"]
        self.q_lmp = np.asarray(subject.digits["little"].base, dtype=float) + off["little_mp"]
        d = [subject.digits[f] for f in FINGERS]
        self.base = np.array([x.base for x in d], dtype=float)  # (4, 3)
        self.r0 = euler_matrix(np.radians(np.array([x.rest for x in d], dtype=float)))  # (4, 3, 3)
        self.L = np.array([x.lengths for x in d], dtype=float)  # (4, 3)
        self.off = np.array([off[f"{f}_tip"] for f in FINGERS])  # (4, 3) in the distal frame
        self.ratio = np.array([t.dip_ratio if f in t.c2_fingers else 0.0 for f in FINGERS])
        self.c5 = np.array([f in t.c5_fingers for f in FINGERS])
        self.smax = np.array([t.limits(f"{f}.MP", "x")[1] * _RAD for f in FINGERS])
        th = subject.digits["thumb"]
        self.t_base = np.asarray(th.base, dtype=float)
        self.t_mount = euler_matrix(np.radians(np.asarray(subject.thumb_mount, dtype=float)))
        self.t_L = np.asarray(th.lengths, dtype=float)
        self.t_off = off["thumb_tip"]
        self.hard = t.thumb_mode == "hard"
        self.gx, self.gy, self.ox = t.thumb_gain_x, t.thumb_gain_y, t.thumb_offset_x * _RAD
        self.n = 20 if self.hard else 22
        lo, hi = np.full(self.n, -np.inf), np.full(self.n, np.inf)
        for i, f in enumerate(FINGERS):
            lo[_F_MP[i]], hi[_F_MP[i]] = t.limits(f"{f}.MP", "x")
            lo[_F_PIP[i]], hi[_F_PIP[i]] = t.pip_range(f)
            if _F_U[i] >= 0:
                lo[_F_U[i]], hi[_F_U[i]] = t.limits(f"{f}.MP", "z")
        (lo[_T0], hi[_T0]), (lo[_T0 + 1], hi[_T0 + 1]) = t.thumb_w1_range()
        lo[_T0 + 2], hi[_T0 + 2] = t.limits("thumb.DIP", "x")
        if not self.hard:
            lo[_T0 + 3], hi[_T0 + 3] = t.limits("thumb.MP", "x")
            lo[_T0 + 4], hi[_T0 + 4] = t.limits("thumb.MP", "y")
        self.lo, self.hi = lo * _RAD, hi * _RAD  # position and rotation stay unbounded
        self.lo[:6], self.hi[:6] = -np.inf, np.inf
        self.c3_cols = [
            (_F_MP[FINGERS.index(a)], _F_MP[FINGERS.index(b)], lo * _RAD, hi * _RAD)
            for a, b, lo, hi in t.c3_pairs
        ]
        self.c3_rlo = np.array([c[2] for c in self.c3_cols])
        self.c3_rhi = np.array([c[3] for c in self.c3_cols])
        self.c3_lo = np.array([t.limits(f"{f}.MP", "x")[0] for f in FINGERS])
        self.c3_hi = np.array([t.limits(f"{f}.MP", "x")[1] for f in FINGERS])
        self.near_mm = 3.0  # see _pip_from_distance
        self._planar_tables()
        self._thumb_grid()
        self._one_tables()

    # ---------------------------------------------------------------------------------------------
    # Forward model with Jacobian

    def fingers(self, x: np.ndarray, jac: bool):
        """Finger tips (F, 4, 3) in H (right-hand model) and d tip / d (MP.x, u, PIP) (F, 4, 3, 3).

        In the finger's MP frame after abduction the chain is planar (constraint 1): flexion about
        local x moves it in the y-z plane; DIP = ratio * PIP.
        """
        mp, pip = x[:, _F_MP], x[:, _F_PIP]
        u = np.zeros_like(mp)
        u[:, _ABD] = x[:, _F_U[_ABD]]
        r = self.ratio
        (l1, l2, l3), (ox, oy, oz) = self.L.T, self.off.T
        a2 = mp + pip
        a3 = a2 + r * pip
        c1, s1, c2, s2, c3, s3 = (
            np.cos(mp),
            np.sin(mp),
            np.cos(a2),
            np.sin(a2),
            np.cos(a3),
            np.sin(a3),
        )
        jy, jz = l1 * c1, l1 * s1  # PIP joint in the flexion plane
        dy, dz = jy + l2 * c2, jz + l2 * s2  # DIP joint
        y = dy + (l3 + oy) * c3 - oz * s3
        z = dz + (l3 + oy) * s3 + oz * c3
        inside = self.c5 & (mp < self.smax)
        k = np.where(self.c5, np.clip(1.0 - mp / self.smax, 0.0, 1.0), 1.0)  # constraint 5
        ab = k * u
        ca, sa = np.cos(ab), np.sin(ab)
        w = np.stack([ca * ox - sa * y, sa * ox + ca * y, z], axis=-1)  # Rz(ab) v
        q = np.einsum("kij,fkj->fki", self.r0, w) + self.base
        if not jac:
            return q, None
        zero = np.zeros_like(mp)
        dab = np.stack([-w[..., 1], w[..., 0], zero], axis=-1)  # e_z x Rz v
        dk = np.where(inside, -1.0 / self.smax, 0.0)
        by = -(z - jz) - r * (z - dz)
        bz = (y - jy) + r * (y - dy)
        d_mp = np.stack([sa * z, -ca * z, y], axis=-1) + (dk * u)[..., None] * dab
        d_u = k[..., None] * dab
        d_pip = np.stack([-sa * by, ca * by, bz], axis=-1)
        dq = np.einsum("kij,fkjc->fkic", self.r0, np.stack([d_mp, d_u, d_pip], axis=-1))
        return q, dq

    def _thumb_angles(self, x: np.ndarray):
        w1x, w1z, dip = x[:, _T0], x[:, _T0 + 1], x[:, _T0 + 2]
        if self.hard:  # the thumb couplings (reference 10 of the paper)
            return w1x, w1z, self.gx * (w1x - self.ox), self.gy * w1z, dip
        return w1x, w1z, x[:, _T0 + 3], x[:, _T0 + 4], dip

    def thumb(self, x: np.ndarray, jac: bool):
        """Thumb tip marker (F, 3) in H and its derivative (F, 3, 3 or 5) by the thumb parameters."""
        w1x, w1z, mpx, mpy, dip = self._thumb_angles(x)
        z0 = np.zeros_like(w1x)
        a1 = self.t_mount @ euler_matrix(np.stack([w1x, z0, w1z], -1))  # W1 = Rz Rx
        o2 = self.t_base + a1[:, :, 1] * self.t_L[0]
        a2 = a1 @ euler_matrix(np.stack([mpx, mpy, z0], -1))  # MP = Ry Rx
        o3 = o2 + a2[:, :, 1] * self.t_L[1]
        cd, sd = np.cos(dip), np.sin(dip)
        # a3 = a2 Rx(dip): y and z columns rotate in their plane
        a3y = a2[:, :, 1] * cd[:, None] + a2[:, :, 2] * sd[:, None]
        a3z = -a2[:, :, 1] * sd[:, None] + a2[:, :, 2] * cd[:, None]
        m = (
            o3
            + a3y * (self.t_L[2] + self.t_off[1])
            + a3z * self.t_off[2]
            + a2[:, :, 0] * self.t_off[0]
        )
        if not jac:
            return m, None
        v1, v2, v3 = m - self.t_base, m - o2, m - o3
        d_w1z = _cross(self.t_mount[:, 2], v1)
        d_w1x = _cross(a1[:, :, 0], v1)
        d_mpy = _cross(a1[:, :, 1], v2)
        d_mpx = _cross(a2[:, :, 0], v2)
        d_dip = _cross(a2[:, :, 0], v3)
        if self.hard:
            cols = [d_w1x + self.gx * d_mpx, d_w1z + self.gy * d_mpy, d_dip]
        else:
            cols = [d_w1x, d_w1z, d_dip, d_mpx, d_mpy]
        return m, np.stack(cols, axis=-1)

    def points(self, s: _State, jac: bool = True):
        """World points (F, 7, 3) mm and, with `jac`, d points / d parameters (F, 7, 3, n)."""
        f = len(s)
        qf, dqf = self.fingers(s.x, jac)
        qt, dqt = self.thumb(s.x, jac)
        q = np.empty((f, _NP, 3))
        q[:, _W] = self.q_wrist
        q[:, _LMP] = self.q_lmp
        q[:, _THUMB] = qt
        q[:, _TIPS] = qf
        sm = s.R * self.mirror  # S = R M: the hand model's frame in the world (mirrored for left)
        v = np.einsum("fij,fkj->fki", sm, q)
        x = s.p[:, None, :] + v
        if not jac:
            return x, None
        j = np.zeros((f, _NP, 3, self.n))
        j[..., 0, 0] = j[..., 1, 1] = j[..., 2, 2] = 1.0
        j[..., _ROT] = _skew_neg(v)
        j[:, _THUMB, :, _T0:] = sm @ dqt
        sj = np.einsum("fij,fkjc->fkic", sm, dqf)  # (F, 4, 3, 3): MP.x, u, PIP
        for i, tip in enumerate(_TIPS):
            j[:, tip, :, _F_MP[i]] = sj[:, i, :, 0]
            j[:, tip, :, _F_PIP[i]] = sj[:, i, :, 2]
            if _F_U[i] >= 0:
                j[:, tip, :, _F_U[i]] = sj[:, i, :, 1]
        return x, j

    # ---------------------------------------------------------------------------------------------
    # Residuals: weighted springs, the soft thumb prior, the temporal prior

    def residuals(self, s: _State, prob: _Problem, jac: bool = True):
        """r (F, m) and J (F, m, n) with cost = 0.5 |r|^2; rows: 21 springs [+2 thumb] [+n temporal]."""
        x, j = self.points(s, jac)
        sw = prob.sw[:, :, None]
        r = [(sw * (x - prob.goals)).reshape(len(s), -1)]
        js = [(j * sw[..., None]).reshape(len(s), -1, self.n)] if jac else []
        rp, jp = self.prior_rows(s, prob, jac)
        r, js = r + rp, js + jp
        r = np.concatenate(r, axis=1) if len(r) > 1 else r[0]
        if not jac:
            return r, None
        return r, (np.concatenate(js, axis=1) if len(js) > 1 else js[0])

    def prior_rows(self, s: _State, prob: _Problem, jac: bool):
        """The rows after the springs: ([r (F, k)], [J (F, k, n)]) of the soft thumb prior and the
        temporal prior, each present only when in use."""
        r, js = [], []
        if self.table.thumb_mode == "soft":  # a prior of `weight` mm per degree of decoupling
            tw = self.table.thumb_weight * _DEG
            ex = s.x[:, _T0 + 3] - self.gx * (s.x[:, _T0] - self.ox)
            ey = s.x[:, _T0 + 4] - self.gy * s.x[:, _T0 + 1]
            r.append(tw * np.stack([ex, ey], -1))
            if jac:
                jt = np.zeros((len(s), 2, self.n))
                jt[:, 0, _T0], jt[:, 0, _T0 + 3] = -tw * self.gx, tw
                jt[:, 1, _T0 + 1], jt[:, 1, _T0 + 4] = -tw * self.gy, tw
                js.append(jt)
        if prob.prev is not None:  # temporal prior: per mm of position, per degree of angle
            a = math.sqrt(prob.temporal_weight)
            pr = prob.prev
            d = np.empty((len(s), self.n))
            d[:, _P] = s.p - pr.p
            d[:, _ROT] = rotvec_from_matrix(s.R @ np.swapaxes(pr.R, -1, -2)) * _DEG
            d[:, 6:] = (s.x[:, 6:] - pr.x[:, 6:]) * _DEG
            r.append(a * d)
            if jac:
                diag = np.full(self.n, a * _DEG)
                diag[_P] = a
                js.append(np.broadcast_to(np.diag(diag), (len(s), self.n, self.n)))
        return r, js

    # ---------------------------------------------------------------------------------------------
    # One frame (FastFitter.step): the same model on 1-D arrays, fused, few numpy calls

    def _one_tables(self) -> None:
        """Constants of `residuals1`: index arrays that scatter the Jacobian's blocks (one frame)."""
        n = self.n
        self.u_idx = np.where(_F_U >= 0, _F_U, 0)  # (4,) u column (middle: any, times 0)
        self.u_on = (_F_U >= 0).astype(float)
        self.l3oy = self.L[:, 2] + self.off[:, 1]
        self.c5f = self.c5.astype(float)
        self.dk5 = np.where(self.c5, -1.0 / self.smax, 0.0)
        # jacobian template (7, 3, n + 1): identity for the position; column n is a sink for the
        # middle finger's (absent) abduction
        jt = np.zeros((_NP, 3, n + 1))
        jt[:, [0, 1, 2], [0, 1, 2]] = 1.0
        self.j_tmpl = jt
        # w -> w x v for each point's v = S q: entries (row, col, v component, sign)
        ent = [
            (0, 4, 2, 1),
            (0, 5, 1, -1),
            (1, 3, 2, -1),
            (1, 5, 0, 1),
            (2, 3, 1, 1),
            (2, 4, 0, -1),
        ]
        k = np.arange(_NP)[:, None]
        self.rot_dst = np.ravel_multi_index(
            (np.repeat(k, 6, 1), [[e[0] for e in ent]], [[e[1] for e in ent]]), jt.shape
        ).ravel()
        self.rot_src = (k * 3 + [[e[2] for e in ent]]).ravel()
        self.rot_sgn = np.tile([float(e[3]) for e in ent], _NP)
        cols = np.stack([_F_MP, np.where(_F_U >= 0, _F_U, n), _F_PIP], -1)  # (4, 3)
        self.f_dst = (_TIPS[:, None, None], np.arange(3)[None, :, None], cols[:, None, :])
        self.q_tmpl = np.zeros((_NP, 3))
        self.q_tmpl[_W], self.q_tmpl[_LMP] = self.q_wrist, self.q_lmp
        self.t_mount_z = self.t_mount[:, 2].copy()
        self.c3_a = np.array([FINGERS.index(a) for a, _, _, _ in self.table.c3_pairs])
        self.c3_b = np.array([FINGERS.index(b) for _, b, _, _ in self.table.c3_pairs])
        self.c3_ca = np.array([c[0] for c in self.c3_cols])
        self.c3_cb = np.array([c[1] for c in self.c3_cols])
        self.c3_dlo = np.array([c[2] for c in self.table.c3_pairs])
        self.c3_dhi = np.array([c[3] for c in self.table.c3_pairs])

    def _thumb1(self, x: np.ndarray):
        """`thumb` for one frame: tip marker (3,) in H and d tip / d thumb parameters (3, 3 or 5)."""
        th = x[_T0:].tolist()
        w1x, w1z, dip = th[0], th[1], th[2]
        if self.hard:
            mpx, mpy = self.gx * (w1x - self.ox), self.gy * w1z
        else:
            mpx, mpy = th[3], th[4]
        cx, sx, cz, sz = math.cos(w1x), math.sin(w1x), math.cos(w1z), math.sin(w1z)
        # W1 = Rz(w1z) Rx(w1x), MP = Ry(mpy) Rx(mpx) (`euler_matrix` with the other angle 0)
        a1 = self.t_mount @ np.array(
            [[cz, -sz * cx, sz * sx], [sz, cz * cx, -cz * sx], [0, sx, cx]]
        )
        cx, sx, cy, sy = math.cos(mpx), math.sin(mpx), math.cos(mpy), math.sin(mpy)
        a2 = a1 @ np.array([[cy, sy * sx, sy * cx], [0, cx, -sx], [-sy, cy * sx, cy * cx]])
        cd, sd = math.cos(dip), math.sin(dip)
        a1t, a2t = a1.T, a2.T  # rows: the frames' axes
        o2 = self.t_base + a1t[1] * self.t_L[0]
        o3 = o2 + a2t[1] * self.t_L[1]
        ly, lz = self.t_L[2] + self.t_off[1], self.t_off[2]
        m = (
            o3
            + a2t[1] * (cd * ly - sd * lz)
            + a2t[2] * (sd * ly + cd * lz)
            + a2t[0] * self.t_off[0]
        )
        ax = np.stack([a1t[0], self.t_mount_z, a2t[0], a1t[1], a2t[0]])  # W1.x W1.z MP.x MP.y DIP
        v = np.stack([m - self.t_base, m - self.t_base, m - o2, m - o2, m - o3])
        d = ax[:, [1, 2, 0]] * v[:, [2, 0, 1]] - ax[:, [2, 0, 1]] * v[:, [1, 2, 0]]  # (5, 3)
        if self.hard:
            dq = np.stack([d[0] + self.gx * d[2], d[1] + self.gy * d[3], d[4]], -1)
        else:
            dq = d[[0, 1, 4, 2, 3]].T
        return m, dq

    def residuals1(
        self,
        p: np.ndarray,
        rot: np.ndarray,
        x: np.ndarray,
        prob: _Problem,
    ) -> tuple[np.ndarray, np.ndarray]:
        """`residuals` of one frame, fused: r (m,) and J (m, n); p (3,) mm, rot (3, 3), x (n,).

        The same sums as `fingers`, `thumb` and `points` (kept in step by tests/test_fit_fast.py)
        written for one frame: numpy's per-call overhead, not arithmetic, is the cost here.
        """
        n = self.n
        mp, pip = x[_F_MP], x[_F_PIP]
        u = x[self.u_idx] * self.u_on
        r_ = self.ratio
        a2 = mp + pip
        ang = np.concatenate([mp, a2, a2 + r_ * pip])
        cs, sn = np.cos(ang), np.sin(ang)
        c1, c2, c3, s1, s2, s3 = cs[:4], cs[4:8], cs[8:], sn[:4], sn[4:8], sn[8:]
        l1, l2 = self.L[:, 0], self.L[:, 1]
        ox, oz = self.off[:, 0], self.off[:, 2]
        jy, jz = l1 * c1, l1 * s1  # PIP joint in the flexion plane
        dy, dz = jy + l2 * c2, jz + l2 * s2  # DIP joint
        y = dy + self.l3oy * c3 - oz * s3
        z = dz + self.l3oy * s3 + oz * c3
        k = np.minimum(np.maximum(1.0 - self.c5f * mp / self.smax, 0.0), 1.0)  # constraint 5
        ab = k * u
        ca, sa = np.cos(ab), np.sin(ab)
        w0, w1 = ca * ox - sa * y, sa * ox + ca * y
        # [w, d/dMP, d/du, d/dPIP] in each MP's rest frame (fingers' rows), then into H
        wv = np.empty((4, 4, 3))
        wv[0, :, 0], wv[0, :, 1], wv[0, :, 2] = w0, w1, z
        dku = np.where(mp < self.smax, self.dk5, 0.0) * u
        by = -(z - jz) - r_ * (z - dz)
        bz = (y - jy) + r_ * (y - dy)
        wv[1, :, 0], wv[1, :, 1], wv[1, :, 2] = sa * z - dku * w1, -ca * z + dku * w0, y
        wv[2, :, 0], wv[2, :, 1], wv[2, :, 2] = -k * w1, k * w0, 0.0
        wv[3, :, 0], wv[3, :, 1], wv[3, :, 2] = -sa * by, ca * by, bz
        rw = np.matmul(self.r0, wv[..., None])[..., 0]  # (4, 4, 3)
        qt, dqt = self._thumb1(x)
        q = self.q_tmpl.copy()
        q[_TIPS] = rw[0] + self.base
        q[_THUMB] = qt
        sm = rot * self.mirror  # S = R M: the hand model's frame in the world
        v = q @ sm.T
        sw = prob.sw[0]
        res = (v + p - prob.goals[0]) * sw[:, None]
        jac = self.j_tmpl.copy()
        jac.ravel()[self.rot_dst] = v.ravel()[self.rot_src] * self.rot_sgn
        jac[_THUMB, :, _T0:n] = sm @ dqt
        jac[self.f_dst] = (rw[1:] @ sm.T).transpose(1, 2, 0)  # (4, 3, 3): MP.x, u, PIP
        jac = (jac[..., :n] * sw[:, None, None]).reshape(3 * _NP, n)
        r = res.ravel()
        if self.table.thumb_mode == "soft" or prob.prev is not None:
            rs, js = self.prior_rows(_State(p[None], rot[None], x[None]), prob, True)
            return np.concatenate([r] + [a[0] for a in rs]), np.concatenate(
                [jac] + [a[0] for a in js]
            )
        return r, jac

    # ---------------------------------------------------------------------------------------------
    # Feasibility

    def clip(self, xv: np.ndarray) -> np.ndarray:
        """Box bounds, then constraint 3 on the four MP flexions (projection, vectorised)."""
        xv = np.clip(xv, self.lo, self.hi)
        mp = xv[:, _F_MP] * _DEG
        bad = np.zeros(len(xv), dtype=bool)
        for a, b, lo, hi in self.table.c3_pairs:
            dd = mp[:, FINGERS.index(a)] - mp[:, FINGERS.index(b)]
            bad |= (dd < lo) | (dd > hi)
        if np.any(bad):
            # the constraint table's own projection (constraints.project uses the same routine)
            mp[bad] = C.project_c3(mp[bad], self.table, self.c3_lo, self.c3_hi)
            xv[:, _F_MP] = mp * _RAD
        return xv

    # ---------------------------------------------------------------------------------------------
    # Conversions

    def to_pose(self, s: _State) -> Pose:
        """Reduced parameters -> Pose (orientation = R as XYZ Euler, wrist channel 0), feasible."""
        f = len(s)
        xd = s.x * _DEG
        a = np.zeros((f, N_ANGLES, 3))
        a[:, ANGLE_INDEX["thumb.W"]] = self.subject.thumb_mount
        w1 = ANGLE_INDEX["thumb.W1"]
        a[:, w1, 0], a[:, w1, 2] = xd[:, _T0], xd[:, _T0 + 1]
        mp = ANGLE_INDEX["thumb.MP"]
        if self.hard:
            t = self.table
            a[:, mp, 0] = t.thumb_gain_x * (xd[:, _T0] - t.thumb_offset_x)
            a[:, mp, 1] = t.thumb_gain_y * xd[:, _T0 + 1]
        else:
            a[:, mp, 0], a[:, mp, 1] = xd[:, _T0 + 3], xd[:, _T0 + 4]
        a[:, ANGLE_INDEX["thumb.DIP"], 0] = xd[:, _T0 + 2]
        for i, fn in enumerate(FINGERS):
            m = ANGLE_INDEX[f"{fn}.MP"]
            a[:, m, 0] = xd[:, _F_MP[i]]
            if _F_U[i] >= 0:
                k = C.abduction_scale(xd[:, _F_MP[i]], self.smax[i] * _DEG) if self.c5[i] else 1.0
                a[:, m, 2] = k * xd[:, _F_U[i]]
            a[:, ANGLE_INDEX[f"{fn}.PIP"], 0] = xd[:, _F_PIP[i]]
            a[:, ANGLE_INDEX[f"{fn}.DIP"], 0] = self.ratio[i] * xd[:, _F_PIP[i]]
        # A safety net against round-off: a feasible pose comes back unchanged.
        a = C.project(a, self.table, self.subject)
        return Pose(s.p.copy(), np.degrees(euler_from_matrix(s.R)), a)

    def from_pose(self, pose: Pose) -> _State:
        """Pose (any, projected into the constraints first) -> reduced parameters."""
        a = C.project(pose.angles, self.table, self.subject) * _RAD
        f = len(pose)
        xv = np.zeros((f, self.n))
        for i, fn in enumerate(FINGERS):
            m = ANGLE_INDEX[f"{fn}.MP"]
            xv[:, _F_MP[i]] = a[:, m, 0]
            xv[:, _F_PIP[i]] = a[:, ANGLE_INDEX[f"{fn}.PIP"], 0]
            if _F_U[i] >= 0:
                k = np.where(self.c5[i], np.clip(1 - a[:, m, 0] / self.smax[i], 0, 1), 1.0)
                xv[:, _F_U[i]] = np.where(k > 1e-9, a[:, m, 2] / np.maximum(k, 1e-9), 0.0)
        w1, mp = ANGLE_INDEX["thumb.W1"], ANGLE_INDEX["thumb.MP"]
        xv[:, _T0], xv[:, _T0 + 1] = a[:, w1, 0], a[:, w1, 2]
        xv[:, _T0 + 2] = a[:, ANGLE_INDEX["thumb.DIP"], 0]
        if not self.hard:
            xv[:, _T0 + 3], xv[:, _T0 + 4] = a[:, mp, 0], a[:, mp, 1]
        return _State(pose.position.copy(), pose.world_rotation(), self.clip(xv))

    # ---------------------------------------------------------------------------------------------
    # Starts

    def _planar_tables(self) -> None:
        """Per finger, the MP-to-tip-marker distance d as PIP flexes (MP.x = 0), to invert.

        With the marker off the bone axis (dorsal), d first grows a little with PIP, peaks, then
        falls: near full extension two PIP values reach the same distance (two exact solutions).
        The tables hold the two monotonic branches either side of the peak.
        """
        lo, hi = self.lo[_F_PIP], self.hi[_F_PIP]
        b = np.linspace(lo, hi, 257)  # (257, 4)
        cy, cz = self._planar(np.zeros_like(b), b)
        b, d = b.T, np.hypot(cy, cz).T  # (4, 257)
        self.pl = []
        for i in range(4):
            k = int(np.argmax(d[i]))
            up_b, up_d = b[i, : k + 1], np.maximum.accumulate(d[i, : k + 1])  # d rising
            dn_b, dn_d = b[i, k:][::-1], np.maximum.accumulate(d[i, k:][::-1])  # d falling
            self.pl.append((up_b, up_d, dn_b, dn_d))

    def _pip_from_distance(self, d: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """(2, F, 4) PIP (rad) putting the tip marker at distance d (F, 4) from the MP: where two
        branches reach it, [0] is the one nearer `ref` (F, 4) and [1] the other; else both equal."""
        out = np.empty((2,) + d.shape)
        for i, (ub, ud, db, dd) in enumerate(self.pl):
            b_dn = np.interp(d[:, i], dd, db)  # the flexed branch (unique when d < d at PIP = lo)
            b_up = np.interp(d[:, i], ud, ub)
            two = d[:, i] >= ud[0] - 1e-6  # (mm) PIP at its lower bound belongs to both
            pick_up = two & (np.abs(b_up - ref[:, i]) <= np.abs(b_dn - ref[:, i]))
            out[0, :, i] = np.where(pick_up, b_up, b_dn)
            # Just short of full extension the distance is flat in PIP (1 mm short reads as
            # ~20 deg of flexion): there the straight finger is the alternative.
            near = ~two & (d[:, i] >= ud[0] - self.near_mm)
            out[1, :, i] = np.where(
                two, np.where(pick_up, b_dn, b_up), np.where(near, ub[0], out[0, :, i])
            )
        return out

    def _planar(self, mp: np.ndarray, pip: np.ndarray):
        """Tip (y, z) in the flexion plane, (..., 4) arrays (the same sums as `fingers`)."""
        r = self.ratio
        (l1, l2, l3), (oy, oz) = self.L.T, self.off.T[1:]
        a2 = mp + pip
        a3 = a2 + r * pip
        y = l1 * np.cos(mp) + l2 * np.cos(a2) + (l3 + oy) * np.cos(a3) - oz * np.sin(a3)
        z = l1 * np.sin(mp) + l2 * np.sin(a2) + (l3 + oy) * np.sin(a3) + oz * np.cos(a3)
        return y, z

    def _thumb_grid(self) -> None:
        """Thumb tips in H over a grid of (W1.x, W1.z, DIP): the start for the thumb."""
        g = [np.linspace(self.lo[_T0 + i], self.hi[_T0 + i], n) for i, n in enumerate((9, 11, 5))]
        mesh = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
        xv = np.zeros((len(mesh), self.n))
        xv[:, _T0 : _T0 + 3] = mesh
        if not self.hard:  # start the free MP on the couplings
            xv[:, _T0 + 3] = np.clip(
                self.gx * (mesh[:, 0] - self.ox), self.lo[_T0 + 3], self.hi[_T0 + 3]
            )
            xv[:, _T0 + 4] = np.clip(self.gy * mesh[:, 1], self.lo[_T0 + 4], self.hi[_T0 + 4])
        self.tg_x = xv[:, _T0:]  # (W1.x, W1.z, DIP) order, DIP fastest
        self.tg_q, _ = self.thumb(xv, False)
        self.tg_ndip = len(g[2])
        self.tg_q2 = (self.tg_q**2).sum(1)
        # a finer grid for the nearest-tip start alone (FastFitter), about 4-8 deg apart
        g = [np.linspace(self.lo[_T0 + i], self.hi[_T0 + i], n) for i, n in enumerate((13, 17, 11))]
        mesh = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
        xv = np.zeros((len(mesh), self.n))
        xv[:, _T0 : _T0 + 3] = mesh
        if not self.hard:
            xv[:, _T0 + 3] = np.clip(
                self.gx * (mesh[:, 0] - self.ox), self.lo[_T0 + 3], self.hi[_T0 + 3]
            )
            xv[:, _T0 + 4] = np.clip(self.gy * mesh[:, 1], self.lo[_T0 + 4], self.hi[_T0 + 4])
        self.fg_x = xv[:, _T0:]
        self.fg_q, _ = self.thumb(xv, False)
        self.fg_q2 = (self.fg_q**2).sum(1)

    def thumb_nearest(self, target: np.ndarray) -> np.ndarray:
        """Thumb parameters (F, 3 or 5) of the grid tip nearest `target` (F, 3) in H (a start)."""
        return self.fg_x[np.argmin(self.fg_q2 - 2.0 * target @ self.fg_q.T, axis=1)]

    def joint_start(
        self,
        sm: np.ndarray,
        p: np.ndarray,
        goals: np.ndarray,
        ref: np.ndarray,
        thumb: bool = True,
        alt: bool = False,
    ):
        """Joint parameters (F, n) from each digit's tip goal, given the palm (S = R M, p).

        Fingers: abduction from the tip's direction, then the planar 2-link IK (DIP = ratio PIP);
        thumb (unless not `thumb`): `thumb_ik`.  A digit without its goal keeps `ref` (F, n).
        With `alt`, returns (x, alts): alts [(rows (F,) bool, x_alt (rows, n))], per finger that
        has a second IK branch in some rows, x with that finger on its other branch.
        """
        xv = ref.copy()
        loc = np.einsum("fij,fki->fkj", sm, goals - p[:, None, :])  # goals in H (right-hand model)
        wt = np.einsum(
            "kij,fki->fkj", self.r0, loc[:, _TIPS] - self.base
        )  # in each MP's rest frame
        ox = self.off[:, 0]
        rho = np.sqrt(np.maximum(wt[..., 0] ** 2 + wt[..., 1] ** 2 - ox**2, 0.0))
        ang = np.arctan2(wt[..., 1], wt[..., 0])
        z1 = (ang - np.arctan2(rho, ox) + np.pi) % (2 * np.pi) - np.pi  # finger pointing distally
        z2 = (ang - np.arctan2(-rho, ox) + np.pi) % (2 * np.pi) - np.pi  # curled back past 90
        zlo, zhi = np.full(4, 0.0), np.full(4, 0.0)
        zlo[_ABD], zhi[_ABD] = self.lo[_F_U[_ABD]], self.hi[_F_U[_ABD]]
        dist1 = np.maximum(zlo - z1, 0) + np.maximum(z1 - zhi, 0)
        dist2 = np.maximum(zlo - z2, 0) + np.maximum(z2 - zhi, 0)
        first = dist1 <= dist2
        ab = np.where(first, z1, z2)
        py = np.where(first, rho, -rho)
        pz = wt[..., 2]
        d = np.hypot(py, pz)
        pip2 = self._pip_from_distance(d, ref[:, _F_PIP])  # (2, F, 4): preferred, the other
        cy, cz = self._planar(np.zeros_like(pip2), pip2)
        mp2 = (np.arctan2(pz, py) - np.arctan2(cz, cy) + np.pi) % (2 * np.pi) - np.pi
        # Of the two branches per finger, the combination that keeps MP.x inside its range and
        # constraint 3 (neighbour flexion differences), else the fewest departures from preferred.
        flips = (np.arange(16)[:, None] >> np.arange(4)) & 1  # (16, 4)
        mpc = np.where(flips[None].astype(bool), mp2[1][:, None], mp2[0][:, None])  # (F, 16, 4)
        bad = np.maximum(self.lo[_F_MP] - mpc, 0) + np.maximum(mpc - self.hi[_F_MP], 0)
        # constraint 5: the abduction must fit the range k(MP.x) [smin, smax] of that branch
        kc = np.where(self.c5, np.clip(1.0 - mpc / self.smax, 0.0, 1.0), 1.0)
        zl, zh = kc * np.where(self.c5, zlo, 0.0), kc * zhi
        zl = np.where(self.c5, zl, zlo)
        bad += np.maximum(zl - ab[:, None], 0) + np.maximum(ab[:, None] - zh, 0)
        bad = bad.sum(-1) * _DEG
        mpd = mpc * _DEG
        for fa, fb, lo, hi in self.table.c3_pairs:
            dd = mpd[..., FINGERS.index(fa)] - mpd[..., FINGERS.index(fb)]
            bad += np.maximum(lo - dd, 0) + np.maximum(dd - hi, 0)
        bad = np.where(bad > 0.5, bad, 0.0)  # (deg) the IK is approximate: near a limit is inside
        combo = np.argmin(bad + 1e-3 * flips.sum(1), axis=1)
        fl = flips[combo].astype(bool)  # (F, 4)
        pip = np.where(fl, pip2[1], pip2[0])
        mp = np.clip(np.where(fl, mp2[1], mp2[0]), self.lo[_F_MP], self.hi[_F_MP])
        k = np.where(self.c5, np.clip(1.0 - mp / self.smax, 0.0, 1.0), 1.0)
        u = np.where(k > 1e-3, ab / np.maximum(k, 1e-3), 0.0)
        have = ~np.isnan(goals[:, _TIPS, 0])
        for i in range(4):
            h = have[:, i]
            xv[h, _F_MP[i]], xv[h, _F_PIP[i]] = mp[h, i], pip[h, i]
            if _F_U[i] >= 0:
                xv[h, _F_U[i]] = u[h, i]
        h = ~np.isnan(goals[:, _THUMB, 0]) & thumb
        if np.any(h):
            xv[h, _T0:] = self.thumb_ik(loc[h, _THUMB], ref[h, _T0:])
        if not alt:
            return self.clip(xv)
        # the other IK branch, one finger at a time: [(rows (F,) bool, x (F, n))]
        two = (np.abs(pip2[1] - pip2[0]) > 1e-9) & have
        alts = []
        for i in np.nonzero(two.any(0))[0]:
            h = two[:, i]
            xa = xv[h].copy()
            o = (~fl[h, i]).astype(int)  # the branch not taken
            mpa = np.clip(mp2[o, np.nonzero(h)[0], i], self.lo[_F_MP[i]], self.hi[_F_MP[i]])
            xa[:, _F_MP[i]], xa[:, _F_PIP[i]] = mpa, pip2[o, np.nonzero(h)[0], i]
            if _F_U[i] >= 0:
                ka = np.clip(1.0 - mpa / self.smax[i], 0.0, 1.0) if self.c5[i] else 1.0
                xa[:, _F_U[i]] = np.where(ka > 1e-3, ab[h, i] / np.maximum(ka, 1e-3), 0.0)
            alts.append((h, self.clip(xa)))
        return self.clip(xv), alts

    def thumb_ik(self, target: np.ndarray, ref: np.ndarray, iters: int = 15) -> np.ndarray:
        """Thumb parameters (F, 3 or 5) whose tip marker is nearest `target` (F, 3) in H.

        One start per DIP slice of the grid (the thumb tip is often reached by two thumb
        configurations, which differ most in DIP), a small damped Gauss-Newton on the thumb alone,
        then the best; ties go to the solution nearest `ref` (F, 3 or 5).
        """
        f, nt = len(target), self.n - _T0
        d2 = self.tg_q2 - 2.0 * target @ self.tg_q.T  # squared distance less |target|^2
        best = np.argmin(d2.reshape(f, -1, self.tg_ndip), axis=1)  # (F, ndip): per DIP slice
        cand = self.tg_x.reshape(-1, self.tg_ndip, nt)[best, np.arange(self.tg_ndip)]
        k = self.tg_ndip
        xs = np.zeros((f * k, self.n))
        xs[:, _T0:] = cand.reshape(-1, nt)
        tg = np.repeat(target, k, axis=0)
        lo, hi = self.lo[_T0:], self.hi[_T0:]
        lam = np.full(f * k, 1e-3)
        q, jq = self.thumb(xs, True)
        e = q - tg
        cost = (e * e).sum(1)
        act = np.arange(f * k)  # rows still improving
        for _ in range(iters):
            xa, ea, ja, ca, la = xs[act], e[act], jq[act], cost[act], lam[act]
            h = np.swapaxes(ja, 1, 2) @ ja
            g = np.einsum("fmi,fm->fi", ja, ea)
            dg = np.maximum(np.diagonal(h, axis1=1, axis2=2), 1e-9)
            step = _spd_solve(h + (la[:, None] * dg)[:, None, :] * np.eye(nt), -g)
            xn = xa.copy()
            xn[:, _T0:] = np.clip(xa[:, _T0:] + step, lo, hi)
            qn, jn = self.thumb(xn, True)
            en = qn - tg[act]
            cn = (en * en).sum(1)
            ok = cn < ca
            sel = act[ok]
            xs[sel], e[sel], jq[sel], cost[sel] = xn[ok], en[ok], jn[ok], cn[ok]
            lam[act] = np.where(ok, np.maximum(la / 3, 1e-9), la * 4)
            # a start only: the full fit refines, so stop at 1e-6 relative (or 0.1 um)
            fin = (cn < 1e-8) | (ok & (ca - cn <= 1e-6 * ca)) | (lam[act] > 1e6)
            act = act[~fin]
            if act.size == 0:
                break
        cost = cost.reshape(f, k)
        sol = xs[:, _T0:].reshape(f, k, nt)
        near = cost <= cost.min(1, keepdims=True) + 1e-6  # within 1e-3 mm: equally exact
        dist = np.where(near, ((sol - ref[:, None]) ** 2).sum(-1), np.inf)
        return sol[np.arange(f), np.argmin(dist, axis=1)]

    def palm_starts(self, goals: np.ndarray) -> tuple[_State, _State]:
        """The two palms that put the wrist and little-MP markers on their goals with the middle tip
        in finger III's plane (Postulates 2-4, Figure 7).  goals (F, 7, 3) with those three present.
        """
        gw, gt, gl = goals[:, _W], goals[:, _MID], goals[:, _LMP]
        n_mid = self.r0[1][:, 0]  # normal of finger III's flexion plane in H
        c_t = n_mid @ (self.base[1] - self.q_wrist) + self.off[1, 0]
        dl = self.q_lmp - self.q_wrist
        c_l = n_mid @ dl
        u1, u2 = gt - gw, gl - gw
        g11, g12, g22 = (u1 * u1).sum(1), (u1 * u2).sum(1), (u2 * u2).sum(1)
        det = g11 * g22 - g12 * g12 + 1e-9
        al, be = (g22 * c_t - g12 * c_l) / det, (g11 * c_l - g12 * c_t) / det
        a0 = al[:, None] * u1 + be[:, None] * u2
        nrm = _cross(u1, u2)
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
        t = np.sqrt(np.maximum(1.0 - (a0 * a0).sum(1), 0.0))[:, None]
        e2 = dl - (n_mid @ dl) * n_mid
        e2 /= np.linalg.norm(e2)
        hand = np.stack([n_mid, e2, _cross(n_mid, e2)], axis=0)  # rows: H basis
        out = []
        for sgn in (1.0, -1.0):
            a = a0 + sgn * t * nrm
            a /= np.linalg.norm(a, axis=1, keepdims=True) + 1e-12
            f2 = u2 - (a * u2).sum(1, keepdims=True) * a
            f2 /= np.linalg.norm(f2, axis=1, keepdims=True) + 1e-12
            f3 = self.mirror[0] * _cross(a, f2)  # S = R M has det = mirror
            world = np.stack([a, f2, f3], axis=-1)  # columns
            sm = world @ hand
            p = gw - sm @ self.q_wrist
            out.append(_State(p, sm * self.mirror, np.zeros((len(goals), self.n))))
        return out[0], out[1]

    def kabsch(self, ref: _State, goals: np.ndarray, sw: np.ndarray) -> _State:
        """Place `ref`'s hand shape on the goals by a weighted rigid fit (global start)."""
        q, _ = self.points(
            _State(
                np.zeros_like(ref.p),
                np.broadcast_to(np.diag(self.mirror), ref.R.shape).copy(),
                ref.x,
            ),
            False,
        )
        w = sw**2
        g = np.nan_to_num(goals)
        ws = w.sum(1, keepdims=True) + 1e-12
        cq = (w[..., None] * q).sum(1) / ws
        cg = (w[..., None] * g).sum(1) / ws
        h = np.einsum("fk,fki,fkj->fij", w, q - cq[:, None], g - cg[:, None])
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(vt.swapaxes(1, 2) @ u.swapaxes(1, 2)))
        vt[:, 2] *= d[:, None]
        rot = vt.swapaxes(1, 2) @ u.swapaxes(1, 2)  # maps mirrored model points onto the goals
        sm = rot @ np.diag(self.mirror)  # q above is M q; S = rot M
        p = cg - np.einsum("fij,fj->fi", rot, cq)
        return _State(p, sm * self.mirror, ref.x.copy())


@dataclasses.dataclass
class _Problem:
    """The data of F rows: goals (F, 7, 3) with NaN -> 0, sqrt spring weights sw (F, 7), 0 if missing."""

    goals: np.ndarray
    sw: np.ndarray
    prev: _State | None = None
    temporal_weight: float = 0.0

    def take(self, idx) -> _Problem:
        return _Problem(
            self.goals[idx],
            self.sw[idx],
            None if self.prev is None else self.prev.take(idx),
            self.temporal_weight,
        )


def _problem(model: _Model, goals: np.ndarray, prev=None, temporal_weight=0.0) -> _Problem:
    have = ~np.isnan(goals).any(axis=2)
    return _Problem(np.where(have[..., None], goals, 0.0), have * model.sw, prev, temporal_weight)


def _damped_step(model, h, g, dg, lam, held, tie):
    """The damped Gauss-Newton step (H + lambda diag H) d = -g with `held` parameters fixed and
    the constraint-3 pairs in `tie` (F, 3) moving together (exact elimination: a tied group of MP
    flexions is one variable).  A group with a held member is held.  Returns (d, free)."""
    f, n = g.shape
    free = ~held
    a = h.copy()
    i = np.arange(n)
    a[:, i, i] += lam[:, None] * dg
    rhs = -g
    tied = np.nonzero(tie.any(1))[0]
    if tied.size:
        t = tie[tied]
        rep = np.tile(np.arange(4), (len(tied), 1))  # group representative of each finger
        for k, (_, _, _, _) in enumerate(model.c3_cols):  # pairs chain index-middle-ring-little
            rep[:, k + 1] = np.where(t[:, k], rep[:, k], k + 1)
        rows = np.arange(len(tied))[:, None]
        hf = held[tied][:, _F_MP]
        gh = np.zeros_like(hf)
        for k in range(4):
            gh[rows[:, 0], rep[:, k]] |= hf[:, k]
        hf = gh[rows, rep]
        sub = free[tied]
        sub[:, _F_MP] = ~hf & (rep == np.arange(4))  # members other than the representative go
        p = np.tile(np.eye(n), (len(tied), 1, 1))
        for k in range(4):
            m = rep[:, k] != k
            if np.any(m):
                rr = np.nonzero(m)[0]
                p[rr, _F_MP[k], _F_MP[k]] = 0.0
                p[rr, _F_MP[k], _F_MP[rep[rr, k]]] = 1.0
        pt = np.swapaxes(p, 1, 2)
        a[tied] = pt @ a[tied] @ p
        rhs = rhs.copy()
        rhs[tied] = np.einsum("fji,fj->fi", p, rhs[tied])
        free = free.copy()
        free[tied] = sub
    if not free.all():
        a *= free[:, :, None] & free[:, None, :]
        a[:, i, i] += ~free  # fixed variables: identity rows, zero right-hand side
        rhs = rhs * free
    z = _spd_solve(a, rhs)
    free = ~held
    if tied.size:
        z[tied] = np.einsum("fij,fj->fi", p, z[tied])
        ft = free[tied]
        ft[:, _F_MP] = ~hf  # members move with their group unless the group is held
        free[tied] = ft
    return z, free


def _lm(
    model: _Model,
    s: _State,
    prob: _Problem,
    max_iter: int = 100,
    tol: float = 1e-8,
) -> tuple[_State, np.ndarray, np.ndarray, np.ndarray]:
    """Bounded Levenberg-Marquardt on all rows at once.  Returns state, cost, iterations, converged.

    Marquardt damping (H + lambda diag H) per row, updated from the gain ratio (Nielsen); an
    active set for the bounds and constraint 3; a step is kept only if it lowers the row's cost.
    A row leaves the batch when converged (relative decrease <= tol, a negligible step or
    gradient, or no descent left) or at max_iter (then not converged).
    """
    f = len(s)
    out = s.copy()
    cost_out = np.zeros(f)
    iters = np.zeros(f, dtype=int)
    conv = np.zeros(f, dtype=bool)
    rows = np.arange(f)
    cur = s.copy()
    pr = prob
    r, j = model.residuals(cur, pr)
    cost = 0.5 * (r * r).sum(1)
    lam = np.full(f, 1e-3)
    nu = np.full(f, 2.0)
    for it in range(max_iter):
        if rows.size == 0:
            break
        g = np.einsum("fmi,fm->fi", j, r)
        h = np.swapaxes(j, 1, 2) @ j
        dg = np.maximum(np.diagonal(h, axis1=1, axis2=2), 1e-9)
        xv = cur.x
        at_lo, at_hi = xv <= model.lo + 1e-12, xv >= model.hi - 1e-12
        held = (at_lo & (g > 0)) | (at_hi & (g < 0))
        # Constraint 3 pairs on a limit: (F, 3) at the upper / lower limit of x_a - x_b.
        dd = np.stack([xv[:, ca] - xv[:, cb] for ca, cb, _, _ in model.c3_cols], -1)
        # (within 1e-5 rad: the projection's symmetric corrections may leave a hair's gap)
        c_hi = dd >= model.c3_rhi - 1e-5
        c_lo = dd <= model.c3_rlo + 1e-5
        # Active set: bounds held where the gradient points out; then whatever bound or
        # constraint-3 limit the trial step would cross is held / tied (the pair moves as one) and
        # those rows solved again.  Nothing is released within an iteration; each starts afresh.
        tie = np.zeros_like(c_hi)
        delta, free = _damped_step(model, h, g, dg, lam, held, tie)
        for _ in range(3):
            xn = xv + delta
            dn = np.stack([delta[:, ca] - delta[:, cb] for ca, cb, _, _ in model.c3_cols], -1)
            more = ((at_lo & (xn < model.lo)) | (at_hi & (xn > model.hi))) & free
            tmore = ((c_hi & (dn > 0)) | (c_lo & (dn < 0))) & ~tie
            chg = np.nonzero(more.any(1) | tmore.any(1))[0]
            if chg.size == 0:
                break
            held |= more
            tie |= tmore
            delta[chg], free[chg] = _damped_step(
                model, h[chg], g[chg], dg[chg], lam[chg], held[chg], tie[chg]
            )
        new = _State(
            cur.p + delta[:, _P],
            rotvec_matrix(delta[:, _ROT]) @ cur.R,
            model.clip(xv + delta),
        )
        new.x[:, :6] = 0.0
        r2, j2 = model.residuals(new, pr)
        cost2 = 0.5 * (r2 * r2).sum(1)
        ok = cost2 < cost
        iters[rows] += 1
        step = np.abs(delta).max(1)
        gnorm = np.abs(g * free).max(1)
        # converged: no further decrease within `tol`, a negligible step or gradient, or no step
        # that lowers the cost any more (lambda blew up: a stationary point, often on a bound)
        done = (
            (ok & (cost - cost2 <= tol * cost))
            | (step < 1e-7)
            | (cost <= 1e-22)
            | (gnorm <= 1e-12)
            | (lam > 1e12)
        )
        cost_before = cost.copy()
        if np.any(ok):
            cur.put(ok, new.take(ok))
            r[ok], j[ok], cost[ok] = r2[ok], j2[ok], cost2[ok]
        # Nielsen's damping update from the gain ratio (actual / predicted decrease)
        pred = -(g * delta).sum(1) - 0.5 * np.einsum("fi,fij,fj->f", delta, h, delta)
        rho = (cost_before - cost2) / np.maximum(pred, 1e-300)
        lam = np.where(
            ok, np.maximum(lam * np.maximum(1 / 3, 1 - (2 * rho - 1) ** 3), 1e-12), lam * nu
        )
        nu = np.where(ok, 2.0, nu * 2)
        last = it == max_iter - 1
        if last or np.any(done):
            fin = done | last
            idx = rows[fin]
            out.put(idx, cur.take(fin))
            cost_out[idx] = cost[fin]
            conv[idx] = done[fin]
            keep = ~fin
            rows, cur, r, j = rows[keep], cur.take(keep), r[keep], j[keep]
            cost, lam, nu, pr = cost[keep], lam[keep], nu[keep], pr.take(keep)
    out.R = _orthonormal(out.R)
    return out, cost_out, iters, conv


# --------------------------------------------------------------------------------------------------
# One frame: `_lm` for a single row on 1-D arrays (FastFitter.step)

_BIG_EYE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _spd_solve1(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve one (k, k) symmetric positive definite system a x = b (k,).

    numpy has no triangular solve, and its LU `solve` wakes OpenBLAS's threads (35 us for 20 x 20,
    far more when the other core is busy).  The Cholesky factor of [[a, I], [I, c I]] (c huge)
    holds L^-T in its lower-left block (its product with L^T is the identity), so
    x = L^-T L^-1 b = Y Y^T b from one unthreaded factorisation.
    """
    k = len(b)
    if k not in _BIG_EYE:
        _BIG_EYE[k] = (np.eye(k), np.eye(k) * 1e200)
    eye, big = _BIG_EYE[k]
    m = np.empty((2 * k, 2 * k))
    m[:k, :k], m[k:, :k], m[:k, k:], m[k:, k:] = a, eye, eye, big
    try:
        y = np.linalg.cholesky(m)[k:, :k]
    except np.linalg.LinAlgError:  # not positive definite by round-off: a general solve
        return np.linalg.solve(a, b)
    return y @ (y.T @ b)


def _rotvec_matrix1(v: np.ndarray) -> np.ndarray:
    """`rotvec_matrix` of one rotation vector (3,) radians -> (3, 3)."""
    x, y, z = v.tolist()
    th2 = x * x + y * y + z * z
    th = math.sqrt(th2)
    if th < 1e-8:
        a, b = 1.0 - th2 / 6, 0.5 - th2 / 24
    else:
        a, b = math.sin(th) / th, (1 - math.cos(th)) / th2
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + a * k + b * (k @ k)


def _clip1(model: _Model, xv: np.ndarray) -> np.ndarray:
    """`_Model.clip` of one parameter vector (n,): box bounds, then constraint 3."""
    xv = np.minimum(np.maximum(xv, model.lo), model.hi)
    mp = xv[_F_MP] * _DEG
    dd = mp[model.c3_a] - mp[model.c3_b]
    if ((dd < model.c3_dlo) | (dd > model.c3_dhi)).any():
        # the constraint table's own projection (constraints.project uses the same routine)
        mp = C.project_c3(mp[None], model.table, model.c3_lo, model.c3_hi)[0]
        xv[_F_MP] = mp * _RAD
    return xv


def _damped_step1(model: _Model, h, g, dg, lam: float, held, tie):
    """`_damped_step` for one row: h (n, n), g, dg, held (n,), tie (3,).  Returns (d, free).

    The step solves the reduced system P^T (H + lambda diag H) P z = -P^T g, d = P z, whose
    columns P are the free parameters with each tied constraint-3 group of MP flexions as one
    column (the batch's elimination, written as a selection).
    """
    n = len(g)
    a = h.copy()
    a.ravel()[:: n + 1] += lam * dg
    free = ~held
    if not tie.any():
        sel = np.flatnonzero(free)
        d = np.zeros(n)
        d[sel] = _spd_solve1(a[np.ix_(sel, sel)], -g[sel])
        return d, free
    rep = [0, 1, 2, 3]  # group representative of each finger (pairs chain I-M-R-L)
    for k in range(3):
        if tie[k]:
            rep[k + 1] = rep[k]
    hf = held[_F_MP]
    gh = np.zeros(4, dtype=bool)
    for k in range(4):
        gh[rep[k]] |= hf[k]
    hf = gh[rep]  # a group with a held member is held
    pm = np.eye(n)
    keep = free.copy()
    for k in range(4):
        if rep[k] != k:
            pm[_F_MP[k], _F_MP[rep[k]]] = 1.0
            keep[_F_MP[k]] = False
        elif hf[k]:
            keep[_F_MP[k]] = False
    pm = pm[:, keep]
    z = _spd_solve1(pm.T @ a @ pm, -(pm.T @ g))
    free[_F_MP] = ~hf  # members move with their group unless the group is held
    return pm @ z, free


def _lm1(
    model: _Model, s: _State, prob: _Problem, max_iter: int = 100, tol: float = 1e-8
) -> tuple[_State, float, int, bool, np.ndarray]:
    """`_lm` for one row (s and prob of one frame), the same iteration step for step.

    Returns (state, cost, iterations, converged, r) with r the final residual vector.
    """
    lo, hi = model.lo, model.hi
    ca, cb, rlo, rhi = model.c3_ca, model.c3_cb, model.c3_rlo, model.c3_rhi
    p, rot, xv = s.p[0], s.R[0], s.x[0]
    r, j = model.residuals1(p, rot, xv, prob)
    cost = 0.5 * float(r @ r)
    lam, nu = 1e-3, 2.0
    conv, it = False, 0
    while it < max_iter:
        it += 1
        g = j.T @ r
        h = j.T @ j
        dg = np.maximum(h.diagonal(), 1e-9)
        at_lo, at_hi = xv <= lo + 1e-12, xv >= hi - 1e-12
        held = (at_lo & (g > 0)) | (at_hi & (g < 0))
        dd = xv[ca] - xv[cb]
        c_hi, c_lo = dd >= rhi - 1e-5, dd <= rlo + 1e-5
        tie = np.zeros(3, dtype=bool)
        delta, free = _damped_step1(model, h, g, dg, lam, held, tie)
        for _ in range(3):
            xn = xv + delta
            dn = delta[ca] - delta[cb]
            more = ((at_lo & (xn < lo)) | (at_hi & (xn > hi))) & free
            tmore = ((c_hi & (dn > 0)) | (c_lo & (dn < 0))) & ~tie
            if not (more.any() or tmore.any()):
                break
            held |= more
            tie |= tmore
            delta, free = _damped_step1(model, h, g, dg, lam, held, tie)
        pn = p + delta[_P]
        rn = _rotvec_matrix1(delta[_ROT]) @ rot
        xn = _clip1(model, xv + delta)
        xn[:6] = 0.0
        r2, j2 = model.residuals1(pn, rn, xn, prob)
        cost2 = 0.5 * float(r2 @ r2)
        ok = cost2 < cost
        done = (
            (ok and cost - cost2 <= tol * cost)
            or float(np.abs(delta).max()) < 1e-7
            or cost <= 1e-22
            or float(np.abs(g * free).max()) <= 1e-12
            or lam > 1e12
        )
        # Nielsen's damping update from the gain ratio (actual / predicted decrease)
        pred = -float(g @ delta) - 0.5 * float(delta @ h @ delta)
        rho = (cost - cost2) / max(pred, 1e-300)
        if ok:
            p, rot, xv, r, j, cost = pn, rn, xn, r2, j2, cost2
            lam = max(lam * max(1 / 3, 1 - (2 * rho - 1) ** 3), 1e-12)
            nu = 2.0
        else:
            lam *= nu
            nu *= 2
        if done:
            conv = True
            break
    out = _State(p[None].copy(), _orthonormal(rot[None]), xv[None].copy())
    return out, cost, it, conv, r


# --------------------------------------------------------------------------------------------------
# Starts and selection


def _pick(cost: np.ndarray) -> np.ndarray:
    """(F, S) final costs of S starts -> (F,) chosen start: the lowest, ties to the earlier one."""
    best = cost.min(axis=1, keepdims=True)
    near = cost <= best * (1 + 1e-6) + 1e-12
    return np.argmax(near, axis=1)


def _palm_cost(model: _Model, s: _State, goals: np.ndarray) -> np.ndarray:
    """(F,) spring cost of a start without the thumb's spring (the thumb is placed later)."""
    prob = _problem(model, goals)
    prob.sw[:, _THUMB] = 0.0
    r, _ = model.residuals(s, prob, jac=False)
    return 0.5 * (r * r).sum(1)


def _analytic(
    model: _Model, goals: np.ndarray, ref: np.ndarray, thumb: bool = True, extra: bool = True
) -> list[tuple[np.ndarray, _State]]:
    """Analytic starts as candidates [(rows, state), ...]: the first covers every row.

    Of the two palms the one whose fingers reach their goals better is kept.  Where the two are
    about as good (the little MP close to finger III's plane makes the palm's roll about the
    wrist-middle tip axis ill-determined under noise), palms rolled about that axis are tried too
    and the two best are returned.  The thumb, which takes a search, is placed on the kept palms
    only (with `thumb`; else it keeps `ref`).  With `extra`, also the second palm of ambiguous
    rows and the other IK branch of each finger that has one (see `_Model.joint_start`).
    goals (F, 7, 3) with the wrist, middle tip and little MP present; ref (F, n) for absent digits.
    """
    f = len(goals)
    a, b = model.palm_starts(goals)
    both = _State.concat([a, b])
    gg = np.concatenate([goals, goals])
    both.x = model.joint_start(both.R * model.mirror, both.p, gg, np.tile(ref, (2, 1)), thumb=False)
    c = _palm_cost(model, both, gg).reshape(2, -1).T
    k = _pick(c)
    s = both.take(np.arange(f) + f * k)
    out = [(np.arange(f), s)]
    amb = np.nonzero(c.max(1) < 10 * c.min(1) + 1.0)[0] if extra else np.zeros(0, dtype=int)
    if amb.size:
        ga = goals[amb]
        axis = ga[:, _MID] - ga[:, _W]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True) + 1e-12
        rolls = np.radians(np.arange(30, 360, 30))
        base = s.take(amb)
        cands = [base, both.take(amb + f * (1 - k[amb]))]
        for th in rolls:
            rot = rotvec_matrix(axis * th)
            p = ga[:, _W] + np.einsum("fij,fj->fi", rot, base.p - ga[:, _W])
            cands.append(_State(p, rot @ base.R, base.x.copy()))
        allc = _State.concat(cands)
        gk = np.tile(ga, (len(cands), 1, 1))
        allc.x = model.joint_start(
            allc.R * model.mirror, allc.p, gk, np.tile(ref[amb], (len(cands), 1)), thumb=False
        )
        ck = _palm_cost(model, allc, gk).reshape(len(cands), -1).T  # (A, K)
        order = np.argsort(ck, axis=1, kind="stable")
        na = len(amb)
        best = allc.take(np.arange(na) + na * order[:, 0])
        second = allc.take(np.arange(na) + na * order[:, 1])
        s.put(amb, best)
        out.append((amb, second))
    more = []
    for idx, st in out:
        gi = goals[idx]
        st.x, alts = model.joint_start(st.R * model.mirror, st.p, gi, st.x, thumb, alt=True)
        for h, xa in alts if extra else []:  # the other IK branch of a finger that has one
            more.append((idx[h], _State(st.p[h], st.R[h], xa)))
    return out + more


def _best(
    model: _Model,
    goals: np.ndarray,
    cands: list[tuple[np.ndarray, _State]],
    max_iter: int,
    tol: float,
    prev: _State | None = None,
    temporal_weight: float = 0.0,
) -> tuple[_State, np.ndarray, np.ndarray, np.ndarray]:
    """Fit every candidate start in one batch; per row keep the lowest cost (ties: the earlier).

    goals (F, 7, 3); cands [(rows, state)].  Returns (state, cost, iterations, converged) per row.
    """
    owner = np.concatenate([idx for idx, _ in cands])
    st = _State.concat([c for _, c in cands])
    pv = None if prev is None else prev.take(owner)
    out, cost, it, cv = _lm(
        model, st, _problem(model, goals[owner], pv, temporal_weight), max_iter, tol
    )
    f = len(goals)
    best = np.full(f, np.inf)
    np.minimum.at(best, owner, cost)
    near = cost <= best[owner] * (1 + 1e-6) + 1e-12
    first = np.full(f, len(owner))
    np.minimum.at(first, owner, np.where(near, np.arange(len(owner)), len(owner)))
    return out.take(first), cost[first], it[first], cv[first]


def _kabsch_start(model: _Model, goals: np.ndarray, sw: np.ndarray, ref: _State) -> _State:
    """Reference shape placed rigidly on the goals, then each seen digit re-solved on that palm."""
    s = model.kabsch(ref, goals, sw)
    s.x = model.joint_start(s.R * model.mirror, s.p, goals, s.x)
    return s


def _rest(model: _Model, goals: np.ndarray) -> _State:
    """The rest pose 'open' at the wrist goal (else on the mean of the goals there are): (F, ...)."""
    from ..hand.poses import pose as named_pose

    f = len(goals)
    s = model.from_pose(named_pose("open", model.subject, model.table))
    s = s.take(np.zeros(f, dtype=int))
    pts, _ = model.points(s, False)
    have = ~np.isnan(goals).any(axis=2)
    n = np.maximum(have.sum(1), 1)[:, None]
    shift = np.where(have[..., None], goals - pts, 0.0).sum(1) / n  # 0 without any goal
    shift = np.where(have[:, _W, None], goals[:, _W] - pts[:, _W], shift)
    s.p = s.p + shift
    return s


def _options(opts: dict) -> tuple[int, float]:
    bad = sorted(set(opts) - set(_OPTIONS))
    if bad:
        raise InputError(
            f"unknown option {bad[0]!r} for method fast (options: {', '.join(_OPTIONS)})"
        )
    it = int(opts.get("max_iterations", MAX_ITERATIONS))
    tol = float(opts.get("tolerance", 1e-8))
    if it < 1 or not (0 < tol < 1):
        raise InputError("fast: max_iterations must be >= 1 and tolerance in (0, 1)")
    return it, tol


def _goals_array(goals: np.ndarray) -> np.ndarray:
    g = np.array(goals, dtype=float)
    if g.ndim != 3 or g.shape[1:] != (_NP, 3):
        raise InputError(f"goals must have shape (F, 7, 3), got {g.shape}")
    if np.isinf(g).any():
        raise InputError("goals must be finite numbers (NaN marks a missing point)")
    g[np.isnan(g).any(axis=2)] = np.nan  # a point is missing as a whole
    return g


def _info(iters, conv) -> list[dict]:
    return [{"iterations": int(i), "converged": bool(c)} for i, c in zip(iters, conv)]


# --------------------------------------------------------------------------------------------------
# Public API

CHUNK = 2048  # frames per batch (memory: the Jacobian is ~23 x 22 doubles per frame and start)


def solve(
    subject: Subject,
    goals: np.ndarray,
    table: ConstraintTable | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    warm_start: bool = True,
    temporal_weight: float = 0.0,
    weights: dict[str, float] | None = None,
    init: Pose | None = None,
    hold_unseen: bool = True,
    previous: Pose | None = None,
    **opts,
) -> tuple[Pose, list[dict]]:
    """Fit the constrained hand to F frames of goals; every returned pose is feasible.

    goals: (F, 7, 3) world mm in `POINT_NAMES` order, NaN for a point not seen (its spring has
    weight 0).  weights: spring weights by point name over `PAPER_WEIGHTS`.  Frames with fewer
    than `MIN_GOALS` goals hold the previous frame's pose (the rest pose 'open' at the wrist goal
    when there is none).

    Frames with all seven goals start analytically and are solved together.  Frames with some
    goals missing start from a reference shape placed on their goals: with `warm_start`, the
    nearest earlier complete frame's fit (else the nearest later one), otherwise 'open'; their
    unseen digits keep the reference's angles.  `temporal_weight` > 0 adds a residual on the change
    from the previous frame's fit (per mm and per degree, relative to a unit spring) and so solves
    frame after frame (`FastFitter`).  `init`: a Pose (1 or F frames) to start every frame from.
    `hold_unseen`: a digit whose tip was not seen (its angles touch no goal) keeps the angles it
    had when last seen, in this call or in `previous` (the fitted frame just before the first, e.g.
    the last frame of the previous chunk); see `hold_unseen_digits`.
    Options: max_iterations (MAX_ITERATIONS = 40), tolerance (relative cost decrease, 1e-8).

    Returns (Pose of F frames, per-frame info {"iterations": n, "converged": bool}).
    """
    t = table or default_table()
    max_iter, tol = _options(opts)
    g = _goals_array(goals)
    f = len(g)
    if temporal_weight < 0 or not math.isfinite(temporal_weight):
        raise InputError(f"temporal_weight must be >= 0, got {temporal_weight}")
    if temporal_weight > 0:
        fitter = FastFitter(
            subject,
            t,
            temporal_weight=temporal_weight,
            weights=weights,
            warm_start=warm_start,
            max_iterations=max_iter,
            tolerance=tol,
        )
        if init is not None:
            fitter._prev = fitter.model.from_pose(init[0:1])
        poses, infos = [], []
        for i in range(f):
            pz, inf = fitter.step(g[i])
            poses.append(pz)
            infos.append(inf)
            if progress and ((i + 1) % 100 == 0 or i + 1 == f):
                progress(i + 1, f)
        if not poses:
            return Pose.zeros(0, subject), []
        return Pose.concat(poses), infos

    model = _Model(subject, t, weights)
    have = ~np.isnan(g).any(axis=2)
    n_have = have.sum(1)
    failed = n_have < MIN_GOALS
    full = n_have == _NP
    res = _State(np.zeros((f, 3)), np.tile(np.eye(3), (f, 1, 1)), np.zeros((f, model.n)))
    iters = np.zeros(f, dtype=int)
    conv = np.zeros(f, dtype=bool)
    done = np.zeros(f, dtype=bool)
    init_state = None if init is None else model.from_pose(init)
    total, count = int((~failed).sum()), 0

    def run(rows: np.ndarray, make) -> None:
        """Fit `rows` in chunks; make(chunk rows) -> candidate starts [(local rows, state)]."""
        nonlocal count
        for c0 in range(0, len(rows), CHUNK):
            rr = rows[c0 : c0 + CHUNK]
            st, _, it, cv = _best(model, g[rr], make(rr), max_iter, tol)
            res.put(rr, st)
            iters[rr], conv[rr], done[rr] = it, cv, True
            count += len(rr)
            if progress:
                progress(count, total)

    rest = model.from_pose(_rest_pose(subject, t))

    def from_init(rr) -> list[tuple[np.ndarray, _State]]:
        if init_state is None:
            return []
        st = init_state.take(np.zeros(len(rr), dtype=int) if len(init_state) != f else rr)
        return [(np.arange(len(rr)), st)]

    rows = np.nonzero(full)[0]
    if rows.size:
        run(rows, lambda rr: from_init(rr) + _analytic(model, g[rr], np.tile(rest.x, (len(rr), 1))))
    rows = np.nonzero(~failed & ~full)[0]
    if rows.size:
        ref_idx = _nearest_done(done, rows) if warm_start else np.full(len(rows), -1)
        ref_all = res.take(np.maximum(ref_idx, 0))
        ref_all.x[ref_idx < 0] = rest.x
        pos = np.full(f, -1)
        pos[rows] = np.arange(len(rows))

        def predicted(rr):
            cands = from_init(rr)
            ref = cands[0][1] if cands else ref_all.take(pos[rr])
            gg = g[rr]
            prob = _problem(model, gg)
            cands.append((np.arange(len(rr)), _kabsch_start(model, gg, prob.sw, ref)))
            key = np.nonzero(have[rr][:, [_W, _MID, _LMP]].all(1))[0]
            if key.size:
                for idx, st in _analytic(model, gg[key], ref.x[key]):
                    cands.append((key[idx], st))
            return cands

        run(rows, predicted)
    # failed frames: hold the previous frame's fit (the rest pose at the wrist goal before any)
    if np.any(failed):
        prev = _nearest_done(done, np.nonzero(failed)[0], later=False)
        rows = np.nonzero(failed)[0]
        rs = _rest(model, g[rows])
        held = prev >= 0
        rs.put(held, res.take(prev[held]))
        res.put(rows, rs)
    pose = model.to_pose(res)
    if hold_unseen and warm_start:
        pose = hold_unseen_digits(pose, g, t, subject, previous)
    return pose, _info(iters, conv)


#: Angle channels of each digit, and the tip point that observes them.
_DIGIT_CHANNELS = {
    "thumb": ("thumb.W1", "thumb.MP", "thumb.DIP"),
    **{f: (f"{f}.MP", f"{f}.PIP", f"{f}.DIP") for f in ("index", "middle", "ring", "little")},
}


def hold_unseen_digits(
    pose: Pose,
    goals: np.ndarray,
    table: ConstraintTable,
    subject: Subject,
    previous: Pose | None = None,
) -> Pose:
    """A digit whose tip goal is missing keeps its last seen angles (forward fill over frames).

    Its angles move no goal (no spring pulls them), so the solver leaves them at its start; holding
    the last observed values is the better guess for an occluded finger, and it changes no residual.
    A held finger's MP is clamped into constraint 3's range given its (observed or held)
    neighbours and its abduction into constraint 5's; a frame still infeasible after that keeps the
    solver's angles (the observed fingers are never moved for a held one).  Frames with too few goals
    (failed) already hold the whole previous pose.  goals: (F, 7, 3), NaN = missing.
    """
    a = pose.angles.copy()
    seen = ~np.isnan(goals).any(axis=2)
    n = len(a)
    src = np.concatenate([previous.angles[-1:], a]) if previous is not None and len(previous) else a
    off = len(src) - n
    changed = np.zeros(n, dtype=bool)
    for digit, chans in _DIGIT_CHANNELS.items():
        tip = seen[:, POINT_INDEX[f"{digit}_tip"]]
        known = np.concatenate([np.ones(off, dtype=bool), tip])  # `previous` counts as seen
        idx = np.maximum.accumulate(np.where(known, np.arange(len(src)), -1))[off:]
        hold = ~tip & (idx >= 0) & (seen.sum(1) >= MIN_GOALS)
        if not hold.any():
            continue
        ci = [ANGLE_INDEX[c] for c in chans]
        # a chain of unseen frames takes the last seen frame's (already final) angles
        a[np.nonzero(hold)[0][:, None], ci] = src[idx[hold]][:, ci]
        changed |= hold
    if not changed.any():
        return pose
    # A held finger's MP flexion is clamped into constraint 3's range given its neighbours (the
    # observed fingers stay as fitted), and its abduction into constraint 5's range.
    for finger in FINGERS:
        rows = np.nonzero(~seen[:, POINT_INDEX[f"{finger}_tip"]] & changed)[0]
        if not rows.size:
            continue
        i = ANGLE_INDEX[f"{finger}.MP"]
        lo = np.full(len(rows), table.lo[i, 0])
        hi = np.full(len(rows), table.hi[i, 0])
        for fa, fb, dlo, dhi in table.c3_pairs:
            if finger == fa:
                other = a[rows, ANGLE_INDEX[f"{fb}.MP"], 0]
                lo, hi = np.maximum(lo, other + dlo), np.minimum(hi, other + dhi)
            elif finger == fb:
                other = a[rows, ANGLE_INDEX[f"{fa}.MP"], 0]
                lo, hi = np.maximum(lo, other - dhi), np.minimum(hi, other - dlo)
        a[rows, i, 0] = np.clip(a[rows, i, 0], lo, np.maximum(lo, hi))
        if finger in table.c5_fingers:
            k = C.abduction_scale(a[rows, i, 0], table.hi[i, 0])
            a[rows, i, 2] = np.clip(a[rows, i, 2], k * table.lo[i, 2], k * table.hi[i, 2])
    ok = C.is_feasible(a, table, subject, tol=1e-6)
    keep = changed & ~ok
    a[keep] = pose.angles[keep]
    return Pose(pose.position.copy(), pose.orientation.copy(), a)


def _rest_pose(subject: Subject, table: ConstraintTable) -> Pose:
    from ..hand.poses import pose as named_pose

    return named_pose("open", subject, table)


def _nearest_done(done: np.ndarray, rows: np.ndarray, later: bool = True) -> np.ndarray:
    """For each row, the nearest earlier frame with `done` (else the nearest later one if `later`),
    -1 where there is none."""
    f = len(done)
    idx = np.where(done, np.arange(f), -1)
    before = np.maximum.accumulate(idx)
    out = before[rows]
    if later:
        nxt = np.where(done, np.arange(f), f)
        after = np.minimum.accumulate(nxt[::-1])[::-1]
        a = after[rows]
        out = np.where((out < 0) & (a < f), a, out)
    return out


class FastFitter:
    """Frame-by-frame `fast` fitting for the live tracker: warm start and an optional temporal prior.

    Each step fits one frame from the previous frame's result and from the analytic start (or, when
    the palm's goals are missing, the previous shape placed on the goals), keeping the better one.
    """

    def __init__(
        self,
        subject: Subject,
        table: ConstraintTable | None = None,
        *,
        temporal_weight: float = 0.0,
        weights: dict[str, float] | None = None,
        warm_start: bool = True,
        max_iterations: int = MAX_ITERATIONS,
        tolerance: float = 1e-8,
    ) -> None:
        self.model = _Model(subject, table or default_table(), weights)
        self.temporal_weight = float(temporal_weight)
        self.warm_start = warm_start
        self.max_iterations, self.tolerance = _options(
            {"max_iterations": max_iterations, "tolerance": tolerance}
        )
        self._rest = self.model.from_pose(_rest_pose(subject, self.model.table))
        self._prev: _State | None = None
        self._seen: np.ndarray | None = None  # (7,) points seen in the previous fitted frame
        self.thumb_search_mm = 2.0
        # (mm) a converged warm start with every seen point this near its goal is kept without
        # trying the analytic start (see `step`)
        self.warm_accept_mm = 0.05

    def reset(self) -> None:
        """Forget the previous frame (the next step starts from the goals alone)."""
        self._prev, self._seen = None, None

    def step(self, goals: np.ndarray) -> tuple[Pose, dict]:
        """Fit one frame.  goals: (7, 3) world mm, NaN rows = not seen.  Returns (1-frame Pose, info).

        The warm start (the previous frame's fit) is fitted first; when it converges with every
        seen point within `warm_accept_mm` of its goal and the same points are seen as before, it
        is kept as it is.  Otherwise the analytic start (or the previous shape placed on the goals)
        is fitted too and the lower cost wins (ties: the warm one).
        """
        m = self.model
        g = _goals_array(np.asarray(goals, dtype=float).reshape(1, _NP, 3))
        have = ~np.isnan(g[0]).any(axis=1)
        if have.sum() < MIN_GOALS:
            s = self._prev if self._prev is not None else _rest(m, g)
            self._prev, self._seen = s, None
            return m.to_pose(s), {"iterations": 0, "converged": False}
        prev = self._prev if self.temporal_weight > 0 else None
        prob = _problem(m, g, prev, self.temporal_weight)
        fits = []  # (state, cost, iterations, converged) per start, the warm one first

        def fit(st: _State) -> None:
            fits.append(_lm1(m, st, prob, self.max_iterations, self.tolerance)[:4])

        if self._prev is not None and self.warm_start:
            st, cost, it, cv, r = _lm1(m, self._prev, prob, self.max_iterations, self.tolerance)
            fits.append((st, cost, it, cv))
            if cv and self._seen is not None and (have == self._seen).all():
                d = np.sqrt(np.add.reduceat(r[: 3 * _NP] ** 2, np.arange(0, 3 * _NP, 3)))
                if (d <= self.warm_accept_mm * prob.sw[0]).all():  # d is sw * distance
                    return self._keep(st, it, cv, have)
        ref = self._prev if self._prev is not None else self._rest
        if have[[_W, _MID, _LMP]].all():
            # after the first frame the warm start carries continuity: the analytic start keeps
            # the previous thumb (its search is the costly part) and skips the extra candidates
            first = self._prev is None
            cands = _analytic(m, g, ref.x, thumb=first, extra=first)
            for _, st in cands:
                fit(st)
            st = cands[-1][1]
            if not first and have[_THUMB]:
                # the previous thumb on the new palm: if it misses its goal by more than
                # `thumb_search_mm`, also start the thumb from the nearest grid tip
                tip, _ = m.points(st, False)
                if np.linalg.norm(tip[0, _THUMB] - g[0, _THUMB]) > self.thumb_search_mm:
                    loc = (g[0, _THUMB] - st.p[0]) @ (st.R[0] * m.mirror)
                    alt = st.copy()
                    alt.x[:, _T0:] = m.thumb_nearest(loc[None])
                    fit(alt)
        else:
            fit(_kabsch_start(m, g, prob.sw, ref))
        costs = np.array([c for _, c, _, _ in fits])
        k = int(np.argmax(costs <= costs.min() * (1 + 1e-6) + 1e-12))  # ties: the earlier start
        st, _, it, cv = fits[k]
        return self._keep(st, it, cv, have)

    def _keep(self, st: _State, it: int, cv: bool, have: np.ndarray) -> tuple[Pose, dict]:
        self._prev, self._seen = st, have
        return self.model.to_pose(st), {"iterations": int(it), "converged": bool(cv)}


__all__ = ["FastFitter", "solve"]
