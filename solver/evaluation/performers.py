"""Synthetic performers for the actor-calibration closed loop: a rig's neutral changed as another face.

Two kinds, both built from the rig alone (its neutral, 68 landmark vertices and mesh), so they work
for any rig and use no identity model (ICT-FaceKit's ``identity*.obj`` are kept for held-out tests):

* :func:`smooth_performer` — a smooth random field: Gaussian bumps of 2–5 cm radius and a few of
  1–1.5 cm at random face vertices plus a random symmetric stretch (the benchmark's original kind;
  it favours a smooth identity model);
* :func:`structured_performer` — anatomically structured differences as real faces differ: overall
  proportions (face width, height, depth), nose length / width / projection, jaw width, chin height
  and projection, cheek width and cheekbones, eye spacing and height, mouth width, lip fullness and
  the brow ridge, and finer ones that look like an expression of the rig (eye opening and tilt,
  mouth-corner height, lip gap, brow tilt), each a local translation + scaling of one feature under a soft region mask of
  1–1.5 cm fall-off, with peak offsets up to 1–1.5 cm, random per performer
  (:data:`FEATURES`).

Region masks are built from the 68 iBUG landmark vertices (``rig.landmark_vertices``: nose = 27–35,
jaw = 0–16, …): ``exp(−d²/2r²)`` with ``d`` the distance to the feature's landmark polyline (densely
resampled, so a mask is a tube, not a row of bumps). Mesh components without landmark vertices
(eyeballs, teeth, tongue on ICT) move rigidly with the skin nearest their centroid. The similarity
part at the landmarks (rotation, translation) is removed: it is pose, not face shape.

Expressions are either kept (``warp=False``: the rig's deltas) or carried by the field's local
Jacobian (``warp=True``: the deltas of a face whose shape differs, to first order).

>>> import numpy as np
>>> from solver.rig import Rig
>>> rng = np.random.default_rng(0)
>>> X = rng.normal(0, 5, (400, 3)); X[:68] = rng.normal(0, 5, (68, 3))
>>> rig = Rig(X, np.zeros((1, 400, 3)), ["jawOpen"], np.arange(68))
>>> perf = structured_performer(rig, seed=1)
>>> perf.rig.n_vertices, perf.features["nose_projection"] != 0.0
(400, True)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..actor.identity import _rigid_components, mesh_components
from ..errors import FacecapError
from ..rig import Rig


@dataclass(frozen=True)
class Feature:
    """One structured difference: ``δ(v) = a · mask(v) · (t + s ⊙ (v − c))``.

    ``landmarks``: iBUG indices of its region (consecutive ones are joined into a polyline);
    ``translate`` (3,) and ``scale`` (3,) per unit amplitude ``a`` (rig units; scale about the
    region's landmark centroid ``c``); ``sd`` the amplitude's spread (``a ~ sd·N(0, 1)``, clipped
    to ±2 sd); ``mirror``: the same feature on the mirrored landmarks (x → −x) with x mirrored too
    (a symmetric change); ``reach`` multiplies the mask's fall-off radius.
    """

    landmarks: tuple
    translate: tuple = (0.0, 0.0, 0.0)
    scale: tuple = (0.0, 0.0, 0.0)
    sd: float = 0.3
    mirror: tuple | None = None
    reach: float = 1.0


def _r(a, b):
    return tuple(range(a, b + 1))


#: Structured differences (ICT-like axes: x = the performer's left, y up, z forward; rig units = cm).
#: Spreads are chosen so that ±2 sd gives peak offsets of 0.5–1.5 cm, the range between real adults.
FEATURES: dict[str, Feature] = {
    "face_width": Feature(_r(0, 16) + _r(17, 26), scale=(0.06, 0, 0), sd=1.0, reach=4.0),
    "face_height": Feature(_r(0, 16) + _r(17, 26), scale=(0, 0.06, 0), sd=1.0, reach=4.0),
    "face_depth": Feature(_r(0, 16) + _r(27, 35), scale=(0, 0, 0.06), sd=1.0, reach=4.0),
    "nose_length": Feature(_r(30, 35), translate=(0, -1.0, 0), sd=0.3, reach=1.2),
    "nose_width": Feature(_r(31, 35), scale=(0.25, 0, 0), sd=1.0),
    "nose_projection": Feature(_r(27, 35), translate=(0, 0, 1.0), sd=0.3, reach=1.1),
    "nose_bridge": Feature(_r(27, 29), translate=(0, 0, 1.0), sd=0.2),
    "jaw_width": Feature(_r(2, 5), translate=(-1.0, 0, 0), sd=0.35, mirror=_r(11, 14), reach=1.3),
    "jaw_angle": Feature(_r(3, 5), translate=(0, 0.5, -0.6), sd=0.3, mirror=_r(11, 13)),
    "chin_height": Feature(_r(6, 10), translate=(0, -1.0, 0), sd=0.3, reach=1.2),
    "chin_projection": Feature(_r(7, 9), translate=(0, 0, 1.0), sd=0.3),
    "cheek_width": Feature(_r(0, 2), translate=(-1.0, 0, 0), sd=0.35, mirror=_r(14, 16), reach=1.4),
    "cheekbones": Feature((1, 2, 31, 41), translate=(-0.3, 0, 1.0), sd=0.3, mirror=(15, 14, 35, 46)),
    "eye_spacing": Feature(_r(36, 41), translate=(-1.0, 0, 0), sd=0.2, mirror=_r(42, 47)),
    "eye_height": Feature(_r(36, 47), translate=(0, 1.0, 0), sd=0.25),
    "eye_depth": Feature(_r(36, 47), translate=(0, 0, -1.0), sd=0.25),
    "mouth_width": Feature((48, 60), translate=(-1.0, 0, 0), sd=0.25, mirror=(54, 64)),
    "mouth_height": Feature(_r(48, 67), translate=(0, 1.0, 0), sd=0.3),
    "lip_fullness": Feature(_r(48, 67), translate=(0, 0, 1.0), scale=(0, 0.25, 0), sd=0.3),
    "upper_lip": Feature(_r(48, 54) + _r(61, 63), translate=(0, 0, 1.0), sd=0.2),
    # fine, expression-like differences: a resting face that looks like an expression of the rig
    "eye_opening": Feature(_r(36, 41), scale=(0, 0.35, 0), sd=0.3, mirror=_r(42, 47), reach=0.7),
    "eye_tilt": Feature((36,), translate=(0, 1.0, 0), sd=0.1, mirror=(45,), reach=0.6),
    "mouth_corners": Feature((48, 60), translate=(0, 1.0, 0), sd=0.15, mirror=(54, 64), reach=0.7),
    "lip_gap": Feature(_r(60, 67), scale=(0, 1.0, 0), sd=0.15, reach=0.6),
    "brow_tilt": Feature(_r(17, 19), translate=(0, 1.0, 0), sd=0.15, mirror=_r(24, 26), reach=0.8),
    "brow_inner": Feature((20, 21), translate=(0, 1.0, 0), sd=0.15, mirror=(22, 23), reach=0.8),
    "brow_ridge": Feature(_r(17, 26), translate=(0, 0, 1.0), sd=0.3, reach=1.3),
    "brow_height": Feature(_r(17, 26), translate=(0, 1.0, 0), sd=0.3),
}


@dataclass
class Performer:
    """A synthetic performer: ``rig`` (the changed rig), ``offset_mean`` (mean norm of the neutral's
    change at the landmark vertices, similarity removed), ``features`` (amplitude per feature)."""

    rig: Rig
    offset_mean: float
    features: dict = field(default_factory=dict)


def _polyline(P: np.ndarray, per_cm: float = 4.0) -> np.ndarray:
    """Points along the polyline through P (K, 3), about ``per_cm`` per rig unit."""
    if len(P) < 2:
        return P
    out = [P[:1]]
    for a, b in zip(P[:-1], P[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) * per_cm)))
        out.append(a + (b - a) * np.linspace(0, 1, n + 1)[1:, None])
    return np.vstack(out)


def _feature_field(X: np.ndarray, XL: np.ndarray, feat: Feature, amp: float, radius: float,
                   mirror_x: bool) -> np.ndarray:
    from scipy.spatial import cKDTree

    ids = feat.mirror if mirror_x else feat.landmarks
    P = XL[list(ids)]
    c = P.mean(0)
    d, _ = cKDTree(_polyline(P)).query(X)
    r = radius * feat.reach
    mask = np.exp(-d ** 2 / (2 * r * r))
    sign = np.array([-1.0 if mirror_x else 1.0, 1.0, 1.0])
    t = np.asarray(feat.translate) * sign
    s = np.asarray(feat.scale)
    return amp * mask[:, None] * (t + s * (X - c))


def _finish(rig: Rig, offsets: np.ndarray, warp: bool, jac: np.ndarray | None,
            features: dict) -> Performer:
    """Rigid part removed at the landmarks, non-skin components rigid, deltas kept or warped."""
    from ..geometry.align import umeyama

    X = rig.neutral.astype(np.float64)
    lm = np.asarray(rig.landmark_vertices)
    labels = mesh_components(rig)
    skin = np.isin(labels, np.unique(labels[lm]))
    off = offsets.copy()
    _rigid_components(off, X, labels, skin, 30)
    _, R, t = umeyama(X[lm], X[lm] + off[lm], with_scale=False)     # the pose part
    off = (X + off - t) @ R - X
    deltas = rig.deltas
    if warp:
        if jac is None:
            raise FacecapError("warped expressions need the field's Jacobian")
        J = np.einsum("dc,nde->nce", R, np.eye(3) + jac)
        J[~skin] = R.T                                               # rigid parts: rotation only
        deltas = np.einsum("vcd,nvd->nvc", J, rig.deltas.astype(np.float64)).astype(rig.deltas.dtype)
    perf = Rig(X + off, deltas, list(rig.names), lm, list(rig.regions), rig.face_indices,
               rig.face_offsets, dict(rig.vertex_regions))
    d = off[lm]
    return Performer(perf, float(np.linalg.norm(d - d.mean(0), axis=1).mean()), features)


def structured_performer(rig: Rig, seed: int, warp: bool = False, scale: float = 1.0,
                         strength: float = 1.3, radius: tuple = (1.0, 1.5),
                         features: dict | None = None) -> Performer:
    """A performer whose face differs from the rig's by the structured :data:`FEATURES`.

    Parameters
    ----------
    rig : Rig
        The template (needs its 68 landmark vertices).
    seed : int
        Draws every feature's amplitude (``sd·N(0, 1)``, clipped to ±2 sd) and the masks' fall-off
        radius (uniform in ``radius``, rig units).
    warp : bool
        Carry the expressions by the field's Jacobian (else keep the rig's deltas).
    scale : float
        Rig units per cm (1 for a rig in cm): multiplies amplitudes and radii.
    strength : float
        Multiplies every spread (1.3: peak offsets of 1–1.5 cm on the strongest features, a mean of
        3–6 mm at the landmarks).
    features : dict, optional
        Amplitudes to use instead of random ones (name → a; missing names 0).

    Returns
    -------
    Performer
    """
    if rig.landmark_vertices is None:
        raise FacecapError("structured performers need the rig's 68 landmark vertices")
    rng = np.random.default_rng(seed)
    X = rig.neutral.astype(np.float64)
    XL = X[np.asarray(rig.landmark_vertices)]
    if features is None:
        features = {k: float(np.clip(rng.normal(), -2, 2) * f.sd * strength * scale) for k, f in FEATURES.items()}
    r = float(rng.uniform(*radius)) * scale

    def total(P):
        out = np.zeros_like(P)
        for name, amp in features.items():
            if amp:
                f = FEATURES[name]
                out += _feature_field(P, XL, f, amp, r, False)
                if f.mirror is not None:
                    out += _feature_field(P, XL, f, amp, r, True)
        return out

    off = total(X)
    jac = None
    if warp:     # central differences: the masks are smooth at the scale of h
        h = 0.01 * scale
        jac = np.stack([(total(X + h * e) - total(X - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    return _finish(rig, off, warp, jac, dict(features))


def smooth_performer(rig: Rig, face: np.ndarray, seed: int, mean_offset: float, warp: bool = False,
                     n_bumps: int = 12, n_detail: int = 8) -> Performer:
    """A smooth random change of the neutral scaled to ``mean_offset`` (rig units) at the landmarks.

    ``n_bumps`` Gaussian bumps of 2–5 cm radius and ``n_detail`` of 1–1.5 cm (half the amplitude:
    mouth width, lip and eye shape) at random ``face`` vertices, plus a random symmetric stretch.
    """
    from ..geometry.align import umeyama

    rng = np.random.default_rng(seed)
    X = rig.neutral.astype(np.float64)
    lm = rig.landmark_vertices
    centres = np.vstack([X[rng.choice(face, n_bumps)], X[lm[rng.choice(68, n_detail)]]])
    radii = np.concatenate([rng.uniform(2.0, 5.0, n_bumps), rng.uniform(1.0, 1.5, n_detail)])
    amps = rng.normal(size=(n_bumps + n_detail, 3)) * np.r_[np.ones(n_bumps), 0.5 * np.ones(n_detail)][:, None]
    A = rng.normal(0, 0.04, (3, 3))
    A = 0.5 * (A + A.T)                               # a stretch, not a rotation
    c0 = X[lm].mean(0)

    def fld(P):
        d = P[:, None, :] - centres[None]
        g = np.exp(-(d ** 2).sum(2) / (2 * radii ** 2))                       # (n, K)
        delta = g @ amps + (P - c0) @ A.T
        jac = np.einsum("kc,nk,nkd->ncd", amps, -g / radii ** 2, d) + A   # d delta_c / d x_d
        return delta, jac

    delta, jac = np.zeros_like(X), np.zeros((len(X), 3, 3))
    for a in range(0, len(X), 4096):
        delta[a:a + 4096], jac[a:a + 4096] = fld(X[a:a + 4096])
    _, R, t = umeyama(X[lm], X[lm] + delta[lm], with_scale=False)  # remove the rigid part (pose)
    Y = (X + delta - t) @ R
    jac = np.einsum("dc,nde->nce", R, np.eye(3) + jac) - np.eye(3)     # d Y / d X − I
    off = Y - X
    s = mean_offset / np.linalg.norm(off[lm], axis=1).mean()
    off *= s
    jac *= s
    deltas = rig.deltas
    if warp:
        deltas = np.einsum("vcd,nvd->nvc", np.eye(3) + jac, rig.deltas.astype(np.float64))
    perf = Rig(X + off, deltas, list(rig.names), lm, list(rig.regions), rig.face_indices, rig.face_offsets)
    return Performer(perf, float(np.linalg.norm(off[lm], axis=1).mean()))
