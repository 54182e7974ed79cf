"""The embedded generator's renderer: procedural textures defined on the surfaces (anti-aliased by the pixel
footprint), a ray caster over the rectangles that reach the view, shading (Lambert, specular highlights), sky,
vignetting and sensor noise. Linear radiance in [0, ~1.3]; z-depth in metres (0 = sky).
"""

from __future__ import annotations

import numpy as np

from preprocess.data.synthetic_scene import CAR, FACADE, GROUND, ROAD, ROAD_HALF, TEX_GROUND, Rect

NEAR, FAR = 0.1, 250.0  # metres: the depth range that is drawn
SUN = np.array([0.45, -0.8, 0.35]) / np.linalg.norm([0.45, -0.8, 0.35])  # towards the sun; y down


# --------------------------------------------------------------------------------------------- texturing
def _hash(ix, iy, seed):
    """Integer lattice hash -> float in [0, 1). ix, iy int64 arrays, seed int64 array or int."""
    x = (
        ix.astype(np.int64, copy=False) * 374761393
        + iy.astype(np.int64, copy=False) * 668265263
        + np.asarray(seed, np.int64) * 1442695041
    )
    x = x.astype(np.uint32)  # the low 32 bits (an integer cast wraps)
    x ^= x >> np.uint32(15)
    x *= np.uint32(0x2C1B3C6D)
    x ^= x >> np.uint32(12)
    x *= np.uint32(0x297A2D39)
    x ^= x >> np.uint32(15)
    return x.astype(np.float64) / 4294967296.0


def value_noise(u, v, seed):
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = u - iu, v - iv
    iu, iv = iu.astype(np.int64), iv.astype(np.int64)
    wu, wv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)
    n00, n10 = _hash(iu, iv, seed), _hash(iu + 1, iv, seed)
    n01, n11 = _hash(iu, iv + 1, seed), _hash(iu + 1, iv + 1, seed)
    return (n00 * (1 - wu) + n10 * wu) * (1 - wv) + (n01 * (1 - wu) + n11 * wu) * wv


def fbm(u, v, seed, footprint, base_freq, octaves, persistence=0.55):
    """Band-limited fractal noise in [0, 1]: octaves above half the sampling rate fade out."""
    total = np.zeros_like(u)
    norm = np.zeros_like(u)
    norm2 = np.zeros_like(u)
    seed = np.broadcast_to(np.asarray(seed, np.int64), np.shape(u))
    amp, freq = 1.0, base_freq
    for k in range(octaves):
        w = amp * np.clip(2.0 - 4.0 * freq * footprint, 0.0, 1.0)  # full below 0.25 cycles/px, gone at 0.5
        # the noise only where the octave has weight: a weight of 0 adds exactly 0, so the sum is the same to
        # the bit, and the high octaves reach only the few pixels whose footprint is small enough
        on = w > 0
        if on.all():
            total += w * value_noise(u * freq + 17.3 * k, v * freq - 9.1 * k, seed + 101 * k)
        elif on.any():
            total[on] += w[on] * value_noise(u[on] * freq + 17.3 * k, v[on] * freq - 9.1 * k, seed[on] + 101 * k)
        norm += w
        norm2 += w * w
        amp *= persistence
        freq *= 2.0
    # normalise by the root of the summed squared weights: the contrast stays that of one octave
    # (std about 0.2) however many octaves are mixed
    return 0.5 + (total - 0.5 * norm) / np.sqrt(np.maximum(norm2, 1e-12)), norm


def spots(u, v, seed, footprint, freq, density=0.5):
    """Spot noise in [-1, 1]: at most one disc per lattice cell (cells of 1/freq metres), random radius,
    position and sign; anti-aliased edges; faded out when a disc would be smaller than about a pixel."""
    cu, cv = np.floor(u * freq), np.floor(v * freq)
    iu, iv = cu.astype(np.int64), cv.astype(np.int64)
    present = _hash(iu, iv, seed) < density
    radius = 0.12 + 0.22 * _hash(iu, iv, seed + 1)  # in cells
    edge = np.maximum(footprint * freq, 1e-3)  # a pixel, in cells
    fade = np.clip(radius / edge - 1.0, 0.0, 1.0)  # gone when the radius is under a pixel
    out = np.zeros(np.shape(u))
    on = present & (fade > 0)  # elsewhere the spot is 0: its disc is absent or faded out
    if on.any():
        iu, iv, cu, cv, radius = iu[on], iv[on], cu[on], cv[on], radius[on]
        s = np.broadcast_to(np.asarray(seed, np.int64), np.shape(u))[on]
        cx = radius + (1 - 2 * radius) * _hash(iu, iv, s + 2)
        cy = radius + (1 - 2 * radius) * _hash(iu, iv, s + 3)
        sign = np.where(_hash(iu, iv, s + 4) < 0.5, -1.0, 1.0) * (0.5 + 0.5 * _hash(iu, iv, s + 5))
        dist = np.hypot(u[on] * freq - cu - cx, v[on] * freq - cv - cy)
        disc = np.clip((radius - dist) / edge[on] + 0.5, 0.0, 1.0)
        out[on] = sign * disc * fade[on]
    return out


def soft_step(x, edge, width):
    return np.clip((x - edge) / np.maximum(width, 1e-6) + 0.5, 0.0, 1.0)


def _windows(u, v, footprint):
    """Facade window mask: 1.3 m wide every 2.6 m, 1.5 m tall every 3.2 m, none below 1 m."""
    wu, wv = np.mod(u, 2.6), np.mod(v - 0.9, 3.2)
    aa = np.maximum(footprint, 0.01)
    win = soft_step(wu, 0.6, aa) * soft_step(1.9 - wu, 0.0, aa) * soft_step(wv, 0.8, aa) * soft_step(2.3 - wv, 0.0, aa)
    return win * (v > 1.0)


def shade_material(mat, u, v, ug, vg, seed, colors, footprint, u0):
    """Albedo (M, 3) and specular weight (M,) for M pixels of one material.

    (u, v): metres in the surface's own frame (structure: windows, lane markings, u0 = arc length offset);
    (ug, vg): texture coordinates of the grain (the ground position for road/ground, else (u, v));
    colors (M, 3): base colour of each pixel's surface; footprint: metres per pixel on the surface.
    """
    n1, _ = fbm(ug, vg, seed, footprint, 0.4, 10, persistence=0.9)
    n2, _ = fbm(ug, vg, seed + 7, footprint, 1.5, 5)
    n3, _ = fbm(ug, vg, seed + 13, footprint, 7.0, 3)
    # crisp stains at two scales; the edge is widened with the footprint (anti-aliasing)
    blot = soft_step(n2, 0.62, 0.03 + 1.5 * 1.5 * footprint) + 0.8 * soft_step(n3, 0.66, 0.03 + 1.5 * 7.0 * footprint)
    spec = np.zeros(len(u))
    spot = sum(spots(ug, vg, seed + 31 * k, footprint, fq) for k, fq in enumerate((1.2, 3.1, 7.7)))
    n1 = np.clip(n1 + 0.28 * spot, 0.0, 1.0)
    if mat == GROUND:
        alb = colors * (0.55 + 0.75 * (n1 - 0.5) - 0.25 * blot)[:, None]
    elif mat == ROAD:
        alb = colors * (0.85 + 0.9 * (n1 - 0.5) - 0.3 * blot)[:, None]
        s_along, aa = u + u0, np.maximum(footprint, 0.02)
        centre = soft_step(0.08 - np.abs(v - ROAD_HALF), 0.0, aa) * soft_step(2.0 - np.mod(s_along, 6.0), 0.0, aa)
        edge = soft_step(0.08 - np.abs(v - 0.3), 0.0, aa) + soft_step(0.08 - np.abs(v - (2 * ROAD_HALF - 0.3)), 0.0, aa)
        paint = np.clip(centre + edge, 0, 1) * (0.75 + 0.25 * n2)
        alb = alb * (1 - paint[:, None]) + 0.85 * paint[:, None]
    elif mat == FACADE:
        win = _windows(u, v, footprint)
        tint = _hash(np.floor(u / 2.6).astype(np.int64), np.floor((v - 0.9) / 3.2).astype(np.int64), seed + 3)
        wall = colors * (0.75 + 0.6 * (n1 - 0.5) - 0.35 * blot)[:, None]
        glass = (0.12 + 0.25 * tint)[:, None] * np.array([0.8, 0.9, 1.0]) + 0.1 * (n2[:, None] - 0.5)
        alb = wall * (1 - win[:, None]) + glass * win[:, None]
        spec = win
    elif mat == CAR:
        band = soft_step(v, 1.0, np.maximum(footprint, 0.01))  # upper part: windows
        body = colors * (0.9 + 0.3 * (n1 - 0.5) - 0.25 * blot)[:, None] + 0.05
        glass = np.array([0.1, 0.12, 0.15]) + 0.15 * (n2[:, None] - 0.5)
        alb = body * (1 - band[:, None]) + glass * band[:, None]
        spec = 0.6 + 0.4 * band
    else:  # POLE
        alb = colors * (0.8 + 0.6 * (n1 - 0.5) - 0.3 * blot)[:, None]
    return np.clip(alb, 0.0, 1.0), spec


# --------------------------------------------------------------------------------------------- rendering
def _clip_near(P):
    """Clip a convex polygon (k, 3) in camera coordinates to z >= NEAR."""
    out = []
    k = len(P)
    for i in range(k):
        a, b = P[i], P[(i + 1) % k]
        ina, inb = a[2] >= NEAR, b[2] >= NEAR
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out)


def rect_bounds(rects: list[Rect]) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres of rectangles: centres (n, 3) and radii (n,), metres, road frame."""
    if not rects:
        return np.zeros((0, 3)), np.zeros(0)
    o = np.array([r.o for r in rects])
    half_a = np.array([r.a * r.A for r in rects]) / 2
    half_b = np.array([r.b * r.B for r in rects]) / 2
    radii = np.maximum(np.linalg.norm(half_a + half_b, axis=1), np.linalg.norm(half_a - half_b, axis=1))
    return o + half_a + half_b, radii  # the farthest corner from the centre


def visible_rects(
    bounds: tuple[np.ndarray, np.ndarray], R_wc: np.ndarray, C: np.ndarray, K: np.ndarray, width: int, height: int
) -> np.ndarray:
    """Indices of the rectangles whose bounding sphere reaches the view: depth between NEAR and FAR and inside
    the four side planes of the image (pixels -1 to width / height). Conservative: a rectangle left out would
    have covered no pixel, so the render is the same as with every rectangle, at a cost that depends on the
    scene near the camera only (not on the length of the sequence)."""
    centres, radii = bounds
    c = (centres - C) @ R_wc.T  # camera frame
    r = radii * (1 + 1e-6) + 1e-6  # rounding margin
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    planes = np.array(
        [
            [fx, 0.0, cx + 1.0],  # n . p < 0: left of pixel column -1
            [-fx, 0.0, width - cx],  # right of column ``width``
            [0.0, fy, cy + 1.0],  # above row -1
            [0.0, -fy, height - cy],  # below row ``height``
        ]
    )
    inside = (c @ planes.T + r[:, None] * np.linalg.norm(planes, axis=1) >= 0).all(axis=1)
    return np.flatnonzero(inside & (c[:, 2] - r <= FAR) & (c[:, 2] + r >= NEAR))


def render(
    rects: list[Rect],
    cam_to_world: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    conf: dict,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
):
    """Render linear radiance (H, W, 3) in [0, ~1.3], z-depth (H, W) metres (0 = sky) and the index into
    ``rects`` of the surface seen at each pixel (-1 = sky) for one camera. ``bounds``: ``rect_bounds(rects)``,
    computed once for a scene rendered many times."""
    R_cw, C = cam_to_world[:3, :3], cam_to_world[:3, 3]
    R_wc = R_cw.T
    index = visible_rects(bounds if bounds is not None else rect_bounds(rects), R_wc, C, K, width, height)
    rects = [rects[i] for i in index]
    Kinv = np.linalg.inv(K)
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    rays = np.stack([xs, ys, np.ones_like(xs)], -1) @ Kinv.T  # (H, W, 3), z = 1
    zbuf = np.full((height, width), np.inf)
    sid = np.full((height, width), -1, dtype=np.int64)
    ubuf = np.zeros((height, width))
    vbuf = np.zeros((height, width))
    for k, r in enumerate(rects):
        o = R_wc @ (r.o - C)
        a = R_wc @ r.a
        b = R_wc @ r.b
        corners = np.array([o, o + a * r.A, o + a * r.A + b * r.B, o + b * r.B])
        if corners[:, 2].max() < NEAR or corners[:, 2].min() > FAR:
            continue
        poly = _clip_near(corners) if corners[:, 2].min() < NEAR else corners
        if len(poly) < 3:
            continue
        pix = poly @ K.T
        pix = pix[:, :2] / pix[:, 2:3]
        x0, y0 = np.floor(pix.min(0)).astype(int)
        x1, y1 = np.ceil(pix.max(0)).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1 + 1, width), min(y1 + 1, height)
        if x0 >= x1 or y0 >= y1:
            continue
        n = np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])  # a x b
        d = rays[y0:y1, x0:x1]
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.dot(n, o) / denom
        p = d * t[..., None] - o
        u = p @ a
        v = p @ b
        hit = (t > NEAR) & (t < FAR) & (u >= 0) & (u <= r.A) & (v >= 0) & (v <= r.B)
        zb = zbuf[y0:y1, x0:x1]
        hit &= t < zb * (1 - 1e-9)
        zb[hit] = t[hit]
        sid[y0:y1, x0:x1][hit] = k
        ubuf[y0:y1, x0:x1][hit] = u[hit]
        vbuf[y0:y1, x0:x1][hit] = v[hit]
    depth = np.where(np.isfinite(zbuf), zbuf, 0.0)
    # sky: gradient by elevation of the world ray (at infinity, so consistent between frames)
    dirs_w = rays @ R_cw.T
    dirs_w /= np.linalg.norm(dirs_w, axis=-1, keepdims=True)
    elev = np.clip(-dirs_w[..., 1], 0, 1)
    sky = (
        np.array([0.85, 0.9, 0.95])[None, None, :] * (1 - elev[..., None])
        + np.array([0.45, 0.6, 0.85]) * elev[..., None]
    )
    img = sky.copy()
    hit = sid >= 0
    if hit.any():
        ids = sid[hit]
        z = zbuf[hit]
        dcam = rays[hit]
        pw = (dcam * z[:, None]) @ R_cw.T + C  # world point
        normals = np.array([r.normal for r in rects])[ids]
        viewdir = C - pw
        dist = np.linalg.norm(viewdir, axis=1)
        viewdir /= dist[:, None]
        cos = np.abs(np.sum(normals * viewdir, axis=1))
        f = K[0, 0]
        footprint = dist / (f * np.sqrt(np.maximum(cos, 0.05)))  # metres per pixel on the surface
        u, v = ubuf[hit], vbuf[hit]
        tex = np.array([r.tex for r in rects])[ids]
        ug = np.where(tex == TEX_GROUND, pw[:, 0], u)
        vg = np.where(tex == TEX_GROUND, pw[:, 2], v)
        mats = np.array([r.material for r in rects])[ids]
        seeds = np.array([r.seed for r in rects], dtype=np.int64)[ids]
        colors = np.array([r.color for r in rects])[ids]
        u0 = np.array([r.u0 for r in rects])[ids]
        albedo = np.zeros((len(ids), 3))
        specmask = np.zeros(len(ids))
        for m in np.unique(mats):
            sel = mats == m
            albedo[sel], specmask[sel] = shade_material(
                int(m), u[sel], v[sel], ug[sel], vg[sel], seeds[sel], colors[sel], footprint[sel], u0[sel]
            )
        lambert = 0.45 + 0.6 * np.clip(np.sum(normals * SUN, axis=1), 0, 1)
        rad = albedo * lambert[:, None]
        if conf.get("specular", True):
            refl = 2 * np.sum(normals * SUN, axis=1)[:, None] * normals - SUN
            hl = np.clip(np.sum(refl * viewdir, axis=1), 0, 1) ** 12
            rad = rad + (0.9 * specmask * hl)[:, None]
        img[hit] = rad
    return img, depth, np.where(sid >= 0, index[np.maximum(sid, 0)] if len(index) else -1, -1)


def vignette(width: int, height: int, K: np.ndarray, strength: float = 0.35) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(width), np.arange(height))
    r2 = ((xs - K[0, 2]) ** 2 + (ys - K[1, 2]) ** 2) / (K[0, 2] ** 2 + K[1, 2] ** 2)
    return 1.0 - strength * r2


def to_uint8(radiance: np.ndarray, gain: float, vig, noise_std: float, rng) -> np.ndarray:
    img = radiance * gain
    if vig is not None:
        img = img * vig[..., None]
    if noise_std > 0:
        img = img + rng.normal(0.0, noise_std, img.shape)
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)
