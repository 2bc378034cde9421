"""Person-specific Active Appearance Model refining detector landmarks (paper, Sec. 2D features).

The model (Cootes et al. 2001; Matthews & Baker 2004):

* **shape** — 68-point shapes Procrustes-aligned, PCA in the tangent space; the four similarity
  vectors of the mean (scale·rotation ×2, translation ×2) are orthonormalised in front of the PCA
  vectors, so one linear basis moves the shape in the reference frame and global pose is handled by
  the same inverse-compositional update;
* **warp** — piecewise-affine (:class:`solver.geometry.warp.PiecewiseAffineWarp`) from a small reference frame
  around the mean shape into the image;
* **appearance** — PCA of the shape-free grey patches (each normalised to zero mean, unit variance
  over the face mask).

Fitting is the *Fast Simultaneous Inverse Compositional* algorithm (Tzimiropoulos & Pantic 2013,
"Optimization problems for fast AAM fitting in-the-wild", ICCV): linearising
``‖I(W(p)) − A0(W(Δp)) − Σ (cᵢ+Δcᵢ) Aᵢ(W(Δp))‖²`` and eliminating Δc in closed form gives
``Δp = (Jᵀ P J)⁻¹ Jᵀ P (I(W(p)) − A0)`` with ``J = ∇(A0 + Σ cᵢAᵢ)·∂W/∂p`` and ``P = 1 − AAᵀ`` the
projection out of the appearance subspace, then ``c = Aᵀ(I(W(p)) − A0 − JΔp)``. Because J is linear in
c, the Gram blocks ``JᵢᵀJⱼ`` and ``AᵀJᵢ`` of the per-basis Jacobians ``Jᵢ = ∇Aᵢ·∂W/∂p`` are
precomputed at training time, so ``JᵀPJ`` costs O(n_a²·n_p²) per iteration instead of O(N·n_p²), and
``JᵀPr`` is formed through the gradient of the current appearance instance in O(N·(n_a + n_p)).
The sampling positions of a model instance are the reference pixels moved by ``∂W/∂p·p`` followed
by the similarity (exact for a piecewise-affine warp), so no per-iteration rasterisation is needed. The warp update ``W ← W ∘ W(Δp)⁻¹`` is composed with the
Matthews–Baker vertex approximation and the result is projected back onto the shape model (clipped
to ±3 standard deviations), coarse to fine over the reference-frame scales.

Hand-written because no maintained Python library offers AAM fitting (menpofit, which implements
these algorithms, is no longer maintained and brings the whole menpo stack); OpenCV has none.

A fit that ends with a higher appearance error than the starting landmarks, or moves implausibly far,
falls back to the starting landmarks: the AAM never makes the detector's answer worse on its own
criterion. ``last_fit_`` records what happened on the latest call.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy import sparse

from ..errors import FacecapError, InputFileError
from .aam_shapes import (_apply_sim, _check_image, _check_shapes, _interocular, _mv, _similarity,  # noqa: F401
                         _to_gray, check_shape_model, procrustes_align, select_training_frames)
from ..fileio import atomic_save_npz, read_npz, scalar
from ..geometry.warp import PiecewiseAffineWarp, delaunay_triangles

N_POINTS = 68
FORMAT = "facecap-aam-1"
_MARGIN = 3.0  # reference-frame margin (pixels) around the mean shape, for gradients at the edge
#: Range of the finest reference frame's inter-ocular distance (``ref_iod`` × the largest scale),
#: pixels: below 8 the triangles degenerate; the frame's memory grows with its square (the default
#: 32 needs a few MB, 256 already ~0.5 GB of steepest-descent images while training).
REF_IOD_RANGE = (8.0, 256.0)


@dataclass
class FitInfo:
    """What the latest :meth:`AAM.refine` did."""

    initial_cost: float = float("nan")
    final_cost: float = float("nan")
    iterations: int = 0
    fell_back: bool = False
    reason: str = ""


class _Level:
    """Everything precomputed for one reference-frame scale."""

    def __init__(self, s0: np.ndarray, triangles: np.ndarray, shape_basis: np.ndarray) -> None:
        self.s0 = s0
        size = np.ceil(s0.max(0) + _MARGIN + 1).astype(int)
        self.frame_shape = (int(size[1]), int(size[0]))
        self.warp = PiecewiseAffineWarp(s0, triangles, self.frame_shape, extrapolate=True)
        self.mask = self.warp.inside  # over warp.pixel_flat
        c = s0 - s0.mean(0)
        sim = np.stack([c.ravel(), np.c_[-c[:, 1], c[:, 0]].ravel(),
                        np.tile([1.0, 0.0], N_POINTS), np.tile([0.0, 1.0], N_POINTS)])
        q, _ = np.linalg.qr(np.vstack([sim, shape_basis]).T)
        self.basis = q.T  # (n_p, 136): 4 similarity + shape, orthonormal
        self.n_sim = 4
        self.shape_rows = np.ascontiguousarray(self.basis[self.n_sim:])
        # dW/dp per mask pixel, stored per coordinate as (n_p, N) for fast products
        B = self.basis.reshape(-1, N_POINTS, 2)
        vid = self.warp.vertex_ids[self.mask]
        bary = self.warp.bary[self.mask]
        dW = np.einsum("nk,pnkd->dpn", bary, B[:, vid])
        self.dWx, self.dWy = np.ascontiguousarray(dW[0]), np.ascontiguousarray(dW[1])
        # x and y stacked side by side: (n_p, 2N) and the shape rows alone, for one product each
        self.dW2 = np.ascontiguousarray(np.concatenate([dW[0], dW[1]], axis=1))
        self.dW2_shape = np.ascontiguousarray(self.dW2[self.n_sim:])
        self.pxy = np.concatenate([self.warp.pixel_xy[self.mask][:, 0], self.warp.pixel_xy[self.mask][:, 1]])
        # mask pixel positions = sparse (N, 68) barycentric matrix @ vertices: 3 non-zeros per row
        n = len(vid)
        self.W = sparse.csr_matrix((bary.ravel(), vid.ravel(), np.arange(0, 3 * n + 1, 3)),
                                   shape=(n, N_POINTS))
        # composing warps: the mean linear part Cᵥ (2×2) of the affine maps (ref → image) of the
        # triangles around vertex v is linear in the image vertices: C = (self.C @ s_img).reshape(68, 2, 2)
        tris = np.asarray(triangles)
        D = np.concatenate([s0[tris], np.ones((len(tris), 3, 1))], axis=2)
        lin = np.linalg.inv(D)[:, :2, :]  # (M, 2, 3): affine map of t = (inv(D_t) @ image vertices)ᵀ
        count = np.bincount(tris.ravel(), minlength=N_POINTS).astype(np.float64)
        C = np.zeros((N_POINTS, 2, N_POINTS))
        for t, tri in enumerate(tris):
            for v in tri:
                for j, u in enumerate(tri):
                    C[v, :, u] += lin[t, :, j] / count[v]
        self.C = C.reshape(2 * N_POINTS, N_POINTS)
        self.triangles = tris
        xy = self.warp.pixel_xy[self.mask]
        self.px, self.py = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])
        self.diag = np.arange(self.basis.shape[0])
        self.A0 = self.A = self.G = self.Q = None

    def set_appearance(self, A0_full: np.ndarray, A_full: np.ndarray) -> None:
        """Appearance mean/basis over the whole reference rectangle → mask vectors and Jacobians."""
        h, w = self.frame_shape
        imgs = np.vstack([A0_full[None], A_full]).reshape(-1, h, w)
        gy, gx = np.gradient(imgs, axis=(1, 2))
        m = self.warp.pixel_flat[self.mask]
        self.Gx = np.ascontiguousarray(gx.reshape(len(imgs), -1)[:, m])  # (n_a+1, N) ∂A/∂x
        self.Gy = np.ascontiguousarray(gy.reshape(len(imgs), -1)[:, m])
        self.G2xy = np.ascontiguousarray(np.concatenate([self.Gx, self.Gy], axis=1))  # (n_a+1, 2N)
        self.A0 = A0_full.ravel()[m]
        self.A = np.ascontiguousarray(A_full.reshape(len(A_full), -1)[:, m])  # orthonormal rows
        # steepest-descent images per appearance component Jₖ = ∇Aₖ·∂W/∂p: (n_a+1, N, n_p); only
        # their Gram blocks are kept — J itself is applied through ∇A(c) and ∂W/∂p per iteration
        J = self.Gx[:, :, None] * self.dWx.T[None] + self.Gy[:, :, None] * self.dWy.T[None]
        self.G = np.einsum("kna,lnb->klab", J, J)  # JₖᵀJₗ
        self.n_p = J.shape[2]
        self.G2 = self.G.reshape(len(J), len(J), -1)
        self.Q = np.einsum("mn,knp->kmp", self.A, J)  # AᵀJₖ

    def shape_params(self, s_ref: np.ndarray) -> np.ndarray:
        return self.shape_rows @ (s_ref - self.s0).ravel()


class AAM:
    """Person-specific Active Appearance Model, fitted by Fast-SIC.

    Parameters:
        n_shape: shape components (int) or the fraction of shape variance to keep (float < 1).
        n_appearance: appearance components (int) or fraction of appearance variance (float < 1).
        ref_iod: inter-ocular distance (outer eye corners) of the finest reference frame, pixels.
        scales: reference-frame scales, coarse to fine, relative to ``ref_iod``.
        n_iter: iterations per scale (one number or one per scale).
        shape_prior: weight of a Gaussian prior on the shape parameters (0 = none); it keeps the
            shape plausible when the image evidence is weak.
        max_shape_sd: shape parameters are clipped to ± this many standard deviations.
        blur: Gaussian blur (pixels, at the sampling scale) applied before sampling, 0 = none.
        tolerance: a scale stops iterating once no landmark moves by more than this (image pixels).

    Learned attributes: ``mean_shape_`` (68, 2) unit-norm mean, ``shape_basis_`` (n_s, 136),
    ``shape_sd_`` (n_s,), ``triangles_``, ``appearance_mean_`` / ``appearance_basis_`` (per scale,
    over the reference rectangle), ``n_train_``; ``last_fit_`` (:class:`FitInfo`) after refine.
    """

    def __init__(self, n_shape: int | float = 0.999, n_appearance: int | float = 0.98,
                 ref_iod: float = 32.0, scales: tuple[float, ...] = (0.5, 1.0),
                 n_iter: int | tuple[int, ...] = (3, 3), shape_prior: float = 0.0,
                 max_shape_sd: float = 3.0, blur: float = 0.7, tolerance: float = 0.05) -> None:
        self.n_shape = n_shape
        self.n_appearance = n_appearance
        self.ref_iod = ref_iod
        self.scales = scales
        self.n_iter = n_iter
        self.shape_prior = shape_prior
        self.max_shape_sd = max_shape_sd
        self.blur = blur
        self.tolerance = tolerance

    # ------------------------------------------------------------------------- training

    @staticmethod
    def _n_components(spec, variances: np.ndarray, cap: int) -> int:
        cap = max(0, min(cap, int((variances > 1e-12 * max(variances.max(initial=0), 1e-300)).sum())))
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            return int(min(max(spec, 0), cap))
        frac = float(spec)
        if not 0 < frac <= 1:
            raise FacecapError(f"component fraction must be in (0, 1], got {spec}")
        if cap == 0:
            return 0
        cum = np.cumsum(variances[:cap]) / variances.sum()
        return int(min(cap, np.searchsorted(cum, frac - 1e-12) + 1))

    def _level_scales(self) -> list[float]:
        scales = [float(s) for s in np.atleast_1d(self.scales)]
        if not scales or not all(np.isfinite(scales)) or min(scales) <= 0:
            raise FacecapError(f"AAM scales must be positive, got {self.scales}")
        lo, hi = REF_IOD_RANGE
        iod = float(self.ref_iod) * max(scales)
        if not (np.isfinite(iod) and lo <= float(self.ref_iod) * min(scales) and iod <= hi):
            raise FacecapError(f"AAM reference inter-ocular distance {self.ref_iod:g} px (× scales "
                               f"{', '.join(f'{s:g}' for s in scales)}) must stay within {lo:g}–{hi:g} px "
                               "(default 32; memory grows with its square)")
        return scales

    def check_parameters(self) -> "AAM":
        """Raise :class:`FacecapError` now for parameters training would fail on (or that would need
        absurd memory, e.g. a huge ``ref_iod``); returns self."""
        self._level_scales()
        return self

    def _iters(self) -> list[int]:
        n = len(self._level_scales())
        it = [int(i) for i in np.atleast_1d(self.n_iter)]
        return it * n if len(it) == 1 else it

    def _make_levels(self) -> list[_Level]:
        d0 = _interocular(self.mean_shape_)
        levels = []
        for sc in self._level_scales():
            s0 = self.mean_shape_ * (self.ref_iod * sc / d0)
            s0 = s0 - s0.min(0) + _MARGIN
            levels.append(_Level(s0, self.triangles_, self.shape_basis_))
        return levels

    def _patches(self, image: np.ndarray, points: np.ndarray
                 ) -> list[tuple[np.ndarray, float, np.ndarray]]:
        """Per level: the face region around ``points``, grey, scaled so its IOD ≈ the level's.

        Returns ``(patch float32, f, origin)`` per level: patch coords = (image coords − origin + 0.5)·f
        − 0.5. One crop and grey conversion; each coarser level is resized from the next finer one.
        """
        lo, hi = points.min(0), points.max(0)
        pad = 0.35 * (hi - lo).max() + 4
        x0, y0 = np.floor(np.maximum(lo - pad, 0)).astype(int)
        x1, y1 = np.ceil(np.minimum(hi + pad, [image.shape[1] - 1, image.shape[0] - 1])).astype(int)
        if x1 <= x0 + 2 or y1 <= y0 + 2:
            raise FacecapError("landmarks lie outside the image")
        src = _to_gray(image[y0:y1 + 1, x0:x1 + 1])  # convert only the face region
        origin = np.array([x0, y0], dtype=np.float64)
        iod = max(_interocular(points), 1e-6)
        out: list = [None] * len(self.levels_)
        f_src = 1.0
        for li in range(len(self.levels_) - 1, -1, -1):  # fine to coarse
            f = min(1.0, _interocular(self.levels_[li].s0) / iod)
            ratio = f / f_src
            if ratio < 0.999:
                src = cv2.resize(src, None, fx=ratio, fy=ratio, interpolation=cv2.INTER_AREA)
                f_src = f_src * ratio
            patch = src.astype(np.float32)
            if self.blur > 0:
                patch = cv2.GaussianBlur(patch, (0, 0), self.blur)
            out[li] = (patch, f_src, origin)
        return out

    @staticmethod
    def _normalise(v: np.ndarray, mask: np.ndarray) -> np.ndarray:
        m = v[..., mask]
        mu = m.mean(-1, keepdims=True)
        sd = m.std(-1, keepdims=True) + 1e-6
        return (v - mu) / sd

    def fit(self, images, landmarks) -> "AAM":
        """Train on ``images`` (list of BGR or grey arrays) with their ``landmarks`` (K, 68, 2)."""
        X = _check_shapes(landmarks)
        images = list(images)
        if len(images) != len(X):
            raise FacecapError(f"{len(images)} images but {len(X)} landmark frames")
        ok = np.isfinite(X).all(axis=(1, 2))
        images = [im for im, g in zip(images, ok) if g]
        X = X[ok]
        if len(X) < 3:
            raise FacecapError(f"an AAM needs at least 3 frames with landmarks, got {len(X)}")
        aligned, mean = procrustes_align(X)
        self.mean_shape_ = mean
        self.triangles_ = delaunay_triangles(mean)
        # shape PCA in the tangent space, then orthogonal to the similarity vectors of the mean
        D = (aligned - mean).reshape(len(X), -1)
        c = mean - mean.mean(0)
        sim = np.stack([c.ravel(), np.c_[-c[:, 1], c[:, 0]].ravel(),
                        np.tile([1.0, 0.0], N_POINTS), np.tile([0.0, 1.0], N_POINTS)])
        simq, _ = np.linalg.qr(sim.T)
        D = D - (D @ simq) @ simq.T
        _, sv, vt = np.linalg.svd(D, full_matrices=False)
        var = sv ** 2 / max(len(X) - 1, 1)
        n_s = self._n_components(self.n_shape, var, len(X) - 1)
        self.shape_basis_ = vt[:n_s]
        # standard deviations in unit-norm-mean units; levels rescale them by their frame scale
        self.shape_sd_ = np.sqrt(np.maximum(var[:n_s], 1e-12))
        self.n_train_ = len(X)
        self.levels_ = self._make_levels()
        self.appearance_mean_, self.appearance_basis_ = [], []
        grays = [_check_image(im) for im in images]
        patches = [self._patches(g, pts) for g, pts in zip(grays, X)]
        for li, lev in enumerate(self.levels_):
            vecs = []
            for per_level, pts in zip(patches, X):
                patch, f, origin = per_level[li]
                vecs.append(lev.warp.sample(patch, (pts - origin + 0.5) * f - 0.5))
            V = self._normalise(np.array(vecs, dtype=np.float64), lev.mask)
            A0_full = V.mean(0)
            R = V - A0_full
            Rm = R[:, lev.mask]
            u, sa, _ = np.linalg.svd(Rm, full_matrices=False)
            n_a = self._n_components(self.n_appearance, sa ** 2, len(X) - 1)
            # basis over the whole rectangle that is orthonormal on the mask (same combination of samples)
            A_full = (u[:, :n_a] / sa[:n_a]).T @ R
            h, w = lev.frame_shape
            full0 = np.zeros(h * w)
            full0[lev.warp.pixel_flat] = A0_full
            fullA = np.zeros((n_a, h * w))
            fullA[:, lev.warp.pixel_flat] = A_full
            self.appearance_mean_.append(full0.reshape(h, w))
            self.appearance_basis_.append(fullA.reshape(n_a, h, w))
            lev.set_appearance(full0.reshape(h, w), fullA.reshape(n_a, h, w))
        self.last_fit_ = FitInfo()
        return self

    # ------------------------------------------------------------------------- fitting

    def _check_fitted(self) -> None:
        if not hasattr(self, "levels_"):
            raise FacecapError("the AAM is not trained: call fit() or AAM.load() first")

    @staticmethod
    def _compose(lev: _Level, s_img: np.ndarray, dp: np.ndarray) -> np.ndarray:
        """``W(p) ∘ W(Δp)⁻¹`` by the Matthews–Baker approximation, as image-frame vertices.

        A reference vertex moved by −δ = −(BΔp)ᵥ maps through the affine map of each triangle that
        uses it to ``sᵥ − δ·Lₜ`` (Lₜ the triangle's linear part); the results are averaged, i.e.
        ``sᵥ − δ·Cᵥ`` with ``Cᵥ = mean Lₜ``, which is linear in the current vertices (``lev.C``).
        """
        delta = (dp @ lev.basis).reshape(N_POINTS, 2)
        C = (lev.C @ s_img).reshape(N_POINTS, 2, 2)
        return s_img - delta[:, :1] * C[:, 0] - delta[:, 1:] * C[:, 1]

    def _project(self, lev: _Level, s_img: np.ndarray, sd: np.ndarray
                 ) -> tuple[np.ndarray, complex, complex]:
        """Closest model instance to ``s_img``: clipped shape parameters and the similarity
        (``w``, ``t``, complex) from the reference frame to the image."""
        w, t = _similarity(s_img, lev.s0)
        p = lev.shape_params(_apply_sim(w, t, s_img))
        lim = self.max_shape_sd * sd
        return np.clip(p, -lim, lim), 1.0 / w, -t / w

    @staticmethod
    def _model_shape(lev: _Level, p: np.ndarray, w: complex, t: complex) -> np.ndarray:
        return _apply_sim(w, t, lev.s0 + (p @ lev.shape_rows).reshape(N_POINTS, 2))

    @staticmethod
    def _normalised(lev: _Level, vals: np.ndarray) -> np.ndarray:
        mu = vals.sum() / len(vals)
        sd = np.sqrt(max(vals @ vals / len(vals) - mu * mu, 0.0)) + 1e-6
        return (vals - mu) / sd - lev.A0

    def _residual_model(self, lev: _Level, patch: np.ndarray, p: np.ndarray, w: complex,
                        t: complex) -> np.ndarray:
        """Residual (normalised warped image − A0) for a model instance: the warped pixel positions are
        the reference pixels moved by ∂W/∂p·p, then the similarity (exact for a piecewise-affine warp)."""
        xy = lev.pxy + _mv(p, lev.dW2_shape)
        n = len(lev.px)
        z = w * (xy[:n] + 1j * xy[n:]) + t
        vals = cv2.remap(patch, z.real.astype(np.float32)[None], z.imag.astype(np.float32)[None],
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        return self._normalised(lev, vals.astype(np.float64))

    def _residual_points(self, lev: _Level, patch: np.ndarray, s_patch: np.ndarray) -> np.ndarray:
        """Residual for arbitrary vertices (not necessarily a model instance)."""
        coords = (lev.W @ s_patch).astype(np.float32)
        vals = cv2.remap(patch, coords[None, :, 0], coords[None, :, 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)[0]
        return self._normalised(lev, vals.astype(np.float64))

    def refine(self, image: np.ndarray, initial_landmarks: np.ndarray) -> np.ndarray:
        """Landmarks (68, 2) refined from ``initial_landmarks`` (e.g. the detector's) on ``image``."""
        self._check_fitted()
        init = np.asarray(initial_landmarks, dtype=np.float64)
        if init.shape != (N_POINTS, 2) or not np.isfinite(init).all():
            raise FacecapError(f"initial landmarks must be 68 finite (x, y) points, got {init.shape}")
        gray = _check_image(image)
        info = FitInfo()
        self.last_fit_ = info
        d_init = _interocular(init)
        if d_init < 4:
            info.fell_back, info.reason = True, "face too small"
            return init.copy()
        s = init
        iters = self._iters()
        try:
            patches = self._patches(gray, init)
        except FacecapError:
            info.fell_back, info.reason = True, "face outside the image"
            return init.copy()
        d0 = _interocular(self.mean_shape_)
        for li, lev in enumerate(self.levels_):
            final = li == len(self.levels_) - 1
            patch, f, origin = patches[li]
            sd = self.shape_sd_ * (_interocular(lev.s0) / d0)
            prior = np.zeros(lev.basis.shape[0])
            prior[lev.n_sim:] = self.shape_prior / np.maximum(sd, 1e-9) ** 2
            if final:  # the starting landmarks' error, for the divergence guard
                r0 = self._residual_points(lev, patch, (init - origin + 0.5) * f - 0.5)
                c0 = _mv(lev.A, r0)
                info.initial_cost = float((r0 @ r0 - c0 @ c0) / len(r0))
            p, w, t = self._project(lev, (s - origin + 0.5) * f - 0.5, sd)
            r = self._residual_model(lev, patch, p, w, t)
            Ar = _mv(lev.A, r)
            c = Ar  # appearance parameters of the model instance whose gradient forms J
            best_cost, best = float((r @ r - Ar @ Ar) / len(r)), (p, w, t)
            s_cur = self._model_shape(lev, p, w, t)
            for _ in range(iters[li]):
                ct = np.concatenate(([1.0], c))
                JtJ = (ct @ (ct @ lev.G2)).reshape(lev.n_p, lev.n_p)
                AtJ = np.einsum("k,kmp->mp", ct, lev.Q)
                H = JtJ - AtJ.T @ AtJ  # JᵀPJ
                # Jᵀr through the gradient of the current appearance instance A(c) = A0 + Σ cᵢAᵢ
                Jtr = _mv(lev.dW2, np.tile(r, 2) * _mv(ct, lev.G2xy))
                rhs = Jtr - AtJ.T @ Ar  # JᵀPr
                rhs[lev.n_sim:] += prior[lev.n_sim:] * p
                H[lev.diag, lev.diag] += prior
                try:
                    dp = np.linalg.solve(H, rhs)
                except np.linalg.LinAlgError:
                    break
                if not np.isfinite(dp).all():
                    break
                c = Ar - AtJ @ dp  # Fast-SIC appearance update c = Aᵀ(I(W(p)) − A0 − JΔp)
                p, w, t = self._project(lev, self._compose(lev, s_cur, dp), sd)
                s_new = self._model_shape(lev, p, w, t)
                step = np.abs(s_new - s_cur).max()
                s_cur = s_new
                r = self._residual_model(lev, patch, p, w, t)
                Ar = _mv(lev.A, r)
                info.iterations += 1
                cost = float((r @ r - Ar @ Ar) / len(r))
                if cost < best_cost:
                    best_cost, best = cost, (p, w, t)
                if step < self.tolerance * f:  # converged: no vertex moved by `tolerance` image px
                    break
            s = (self._model_shape(lev, *best) + 0.5) / f - 0.5 + origin
            if final:
                info.final_cost = best_cost
        moved = np.linalg.norm(s - init, axis=1).mean() / d_init
        scale_change = abs(_interocular(s) / d_init - 1)
        if not np.isfinite(s).all():
            info.fell_back, info.reason = True, "non-finite fit"
        elif not info.final_cost < info.initial_cost:
            info.fell_back, info.reason = True, "appearance error grew"
        elif moved > 0.25 or scale_change > 0.25:
            info.fell_back, info.reason = True, "implausible jump"
        return init.copy() if info.fell_back else s

    # ------------------------------------------------------------------------- persistence

    def save(self, path: str | os.PathLike) -> None:
        """Write the trained model as ``.npz`` (atomically)."""
        self._check_fitted()
        arrays = dict(format=np.array(FORMAT), n_shape=np.array(float(self.n_shape)),
                      n_shape_is_int=np.array(isinstance(self.n_shape, (int, np.integer))),
                      n_appearance=np.array(float(self.n_appearance)),
                      n_appearance_is_int=np.array(isinstance(self.n_appearance, (int, np.integer))),
                      ref_iod=np.array(float(self.ref_iod)),
                      scales=np.array(self._level_scales()), n_iter=np.array(self._iters()),
                      shape_prior=np.array(float(self.shape_prior)),
                      max_shape_sd=np.array(float(self.max_shape_sd)), blur=np.array(float(self.blur)),
                      tolerance=np.array(float(self.tolerance)),
                      mean_shape=self.mean_shape_, shape_basis=self.shape_basis_,
                      shape_sd=self.shape_sd_, triangles=self.triangles_,
                      n_train=np.array(self.n_train_))
        for i, (a0, a) in enumerate(zip(self.appearance_mean_, self.appearance_basis_)):
            arrays[f"appearance_mean_{i}"] = a0
            arrays[f"appearance_basis_{i}"] = a
        atomic_save_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "AAM":
        """Read a model written by :meth:`save`; a damaged or inconsistent file is an
        :class:`InputFileError`."""
        path = Path(path)
        if not path.is_file():
            raise InputFileError(f"{path}: AAM file not found")
        z = read_npz(path, "AAM")
        if "format" not in z or str(z["format"]) != FORMAT:
            raise InputFileError(f"{path}: not a facecap AAM .npz (train one with "
                                 f"'python -m solver train-aam')")
        try:
            n_s = int(scalar(z["n_shape"])) if bool(scalar(z["n_shape_is_int"])) else float(scalar(z["n_shape"]))
            n_a = (int(scalar(z["n_appearance"])) if bool(scalar(z["n_appearance_is_int"]))
                   else float(scalar(z["n_appearance"])))
            aam = cls(n_shape=n_s, n_appearance=n_a, ref_iod=float(scalar(z["ref_iod"])),
                      scales=tuple(float(s) for s in z["scales"]),
                      n_iter=tuple(int(i) for i in z["n_iter"]),
                      shape_prior=float(scalar(z["shape_prior"])), max_shape_sd=float(scalar(z["max_shape_sd"])),
                      blur=float(scalar(z["blur"])),
                      tolerance=float(scalar(z["tolerance"])) if "tolerance" in z else 0.05)
            aam.mean_shape_ = np.asarray(z["mean_shape"], np.float64)
            aam.shape_basis_ = np.asarray(z["shape_basis"], np.float64)
            aam.shape_sd_ = np.asarray(z["shape_sd"], np.float64)
            aam.triangles_ = np.asarray(z["triangles"])
            aam.n_train_ = int(scalar(z["n_train"]))
            check_shape_model(aam.mean_shape_, aam.shape_basis_, aam.shape_sd_, aam.triangles_)
            n_levels = len(aam._level_scales())
            aam.appearance_mean_ = [np.asarray(z[f"appearance_mean_{i}"], np.float64) for i in range(n_levels)]
            aam.appearance_basis_ = [np.asarray(z[f"appearance_basis_{i}"], np.float64) for i in range(n_levels)]
            aam.levels_ = aam._make_levels()
            for lev, a0, a in zip(aam.levels_, aam.appearance_mean_, aam.appearance_basis_):
                if a0.shape != lev.frame_shape or a.ndim != 3 or a.shape[1:] != lev.frame_shape:
                    raise ValueError("reference frame size")
                if not (np.isfinite(a0).all() and np.isfinite(a).all()):
                    raise ValueError("non-finite appearance")
                lev.set_appearance(a0, a)
        except FacecapError as exc:
            raise InputFileError(f"{path}: {exc}") from None
        except (ValueError, KeyError, TypeError, IndexError, OverflowError, np.linalg.LinAlgError,
                MemoryError) as exc:
            raise InputFileError(f"{path}: the AAM .npz is damaged or inconsistent ({exc}); "
                                 "train it again with 'python -m solver train-aam'") from None
        aam.last_fit_ = FitInfo()
        return aam

