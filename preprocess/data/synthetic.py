"""The embedded default dataset: KITTI-like driving sequences rendered by ray casting, with ground truth.

A sequence is a car-like camera path (mostly forward, about ``speed`` metres per frame, with turns) along a
textured road lined with building facades, parked cars and poles (occluders) and optional moving cars.
Every surface is a planar rectangle with a procedural texture defined on the surface (or on the ground
plane), so the same 3D point has the same colour in every frame unless a nuisance says otherwise.
Texture octaves finer than the pixel footprint are faded out (anti-aliasing, like mip-mapping).

Nuisances that break the photometric assumption, each a manifest switch: per-frame exposure gain,
vignetting, view-dependent specular highlights (car bodies, windows), moving objects, occlusions (parked
cars and poles). Sensor noise is ``noise_std``.

Output, in the KITTI odometry layout under ``ROOT``:
``sequences/SS/image_2`` (left colour), ``image_3`` (right colour, baseline 0.54 m), ``depth_2`` (KITTI depth
PNG: uint16, metres x 256, 0 = sky/no depth), ``calib.txt`` (P0..P3; cam0 = cam2), ``times.txt`` (10 Hz)
and ``poses/SS.txt`` (camera-to-world of cam0/cam2, world = first camera).
Frames: camera x right, y down, z forward (KITTI/OpenCV).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from preprocess.data.kitti import write_poses_file
from preprocess.data.sequence import write_depth_png
from preprocess.utils.conf import parse_conf_json
from preprocess.utils.errors import DataError, cli_entry, get_logger
from preprocess.utils.outputs import atomic_output, check_output_paths, remove_quietly, temporary_path

CAMERA_HEIGHT = 1.65  # metres above the ground (ground plane y = +CAMERA_HEIGHT in the road frame)
BASELINE = 0.54  # metres, KITTI-like stereo baseline
KITTI_FX, KITTI_W = 718.856, 1241  # focal length scales with the image width
NEAR, FAR = 0.1, 250.0
ROAD_HALF = 4.0  # road half width, metres
LANE = 1.75  # camera lateral offset from the centreline (right lane)
SUN = np.array([0.45, -0.8, 0.35]) / np.linalg.norm([0.45, -0.8, 0.35])  # towards the sun; y down

# material ids
GROUND, ROAD, FACADE, CAR, POLE = range(5)
TEX_LOCAL, TEX_GROUND = 0, 1


def sequence_seed(seed: int, sequence: str) -> int:
    """A per-sequence seed, stable across platforms and Python versions."""
    return int.from_bytes(hashlib.sha256(f"{seed}/{sequence}".encode()).digest()[:4], "little")


def intrinsics(width: int, height: int) -> np.ndarray:
    """KITTI-like pinhole K (pixels) for an image of the given size."""
    f = KITTI_FX * width / KITTI_W
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, height * 0.49], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# ----------------------------------------------------------------------------------------------- road path
@dataclass
class Road:
    """Centreline sampled every ``ds`` metres of arc length: positions (N, 3) and heading psi (N,)."""

    s: np.ndarray
    pos: np.ndarray
    psi: np.ndarray

    def at(self, s):
        s = np.asarray(s, dtype=np.float64)
        x = np.interp(s, self.s, self.pos[:, 0])
        z = np.interp(s, self.s, self.pos[:, 2])
        psi = np.interp(s, self.s, self.psi)
        return np.stack([x, np.zeros_like(x), z], -1), psi


def forward_dir(psi):
    return np.stack([np.sin(psi), np.zeros_like(psi), np.cos(psi)], -1)


def right_dir(psi):
    return np.stack([np.cos(psi), np.zeros_like(psi), -np.sin(psi)], -1)


TURN_RADIUS_M = (18.0, 45.0)  # default range of the turns' radii (the manifest's synthetic.turn_radius_m)


def make_road(
    rng: np.random.Generator,
    length: float,
    ds: float = 0.25,
    turn_radius: tuple[float, float] = TURN_RADIUS_M,
    alternate_turns: bool = False,
) -> Road:
    """Straights joined by turns (radius drawn from ``turn_radius`` metres, 25-90 degrees), starting with a
    straight; each turn's direction drawn at random, or with ``alternate_turns`` the first one drawn and the
    others alternating (left, right, left, ...), so that a short sequence turns both ways."""
    curv = []
    total = 0.0
    straight = True
    first_sign = None
    turns = 0
    while total < length:
        if straight:
            seg = rng.uniform(15.0, 45.0)
            curv += [0.0] * int(seg / ds)
        else:
            radius = rng.uniform(*turn_radius)
            size = np.deg2rad(rng.uniform(25.0, 90.0))
            sign = rng.choice([-1.0, 1.0])  # drawn after the size, always: the same random stream either way
            if alternate_turns:
                first_sign = sign if first_sign is None else first_sign
                sign = first_sign * (-1.0) ** turns
            turns += 1
            angle = size * sign
            seg = abs(angle) * radius
            curv += [np.sign(angle) / radius] * int(seg / ds)
        total += seg
        straight = not straight
    curv = np.array(curv[: int(length / ds) + 1])
    # smooth the curvature so that heading changes continuously (clothoid-like transitions)
    kernel = np.ones(int(6.0 / ds)) / int(6.0 / ds)
    curv = np.convolve(np.pad(curv, (len(kernel), len(kernel)), mode="edge"), kernel, mode="same")[
        len(kernel) : -len(kernel)
    ]
    psi = np.concatenate([[0.0], np.cumsum(curv[:-1] * ds)])
    pos = np.zeros((len(psi), 3))
    step = forward_dir(psi) * ds
    pos[1:] = np.cumsum(step[:-1], axis=0)
    return Road(np.arange(len(psi)) * ds, pos, psi)


# the driving speed profile (``speed_profile: driving``), in metres and frames (10 Hz)
DRIVE_ACCEL = 0.06  # m/frame per frame speeding up (6 m/s^2); braking up to 1.5x this
DRIVE_LATERAL_ACCEL = 0.035  # m/frame^2 in turns (3.5 m/s^2): v^2 * curvature stays below it
PITCH_PER_ACCEL_DEG = 1.0 / DRIVE_ACCEL  # the car pitches 1 degree forward under full braking, back when speeding up
VIBRATION_DEG = 0.25  # per-frame pitch and roll vibration (AR(1), 0.5), degrees


def driving_arc_lengths(rng: np.random.Generator, road: Road, num_frames: int, conf: dict, s0: float) -> np.ndarray:
    """Arc length (metres) of each frame for a car that starts from standstill, speeds up (DRIVE_ACCEL) to a
    cruise speed drawn in [0.55, 1] x ``max_speed`` m/frame, slows for the curvature of the next 15 m
    (DRIVE_LATERAL_ACCEL) and, with probability ``stop_probability``, brakes to a stop of 2-5 frames somewhere
    in the middle of the sequence before driving on at a new cruise speed."""
    vmax = float(conf.get("max_speed", 1.5))
    curvature = np.abs(np.gradient(road.psi, road.s))
    s, v = s0, 0.0
    wait = int(rng.integers(2, 6))  # standing at the start
    cruise = rng.uniform(0.55 * vmax, vmax)
    stop_at = rng.uniform(0.35, 0.7) * num_frames if rng.random() < float(conf.get("stop_probability", 0.3)) else None
    out = []
    for t in range(num_frames):
        out.append(s)
        if wait > 0:
            wait, v = wait - 1, 0.0
            continue
        ahead = np.interp(np.linspace(s, s + 15.0, 16), road.s, curvature).max()
        limit = min(cruise, np.sqrt(DRIVE_LATERAL_ACCEL / max(ahead, 1e-9)))
        if stop_at is not None and t >= stop_at:
            limit = 0.0
            if v <= 0.0:
                stop_at, wait, cruise = None, int(rng.integers(2, 6)), rng.uniform(0.55 * vmax, vmax)
                continue
        v = max(v + float(np.clip(limit - v, -1.5 * DRIVE_ACCEL, DRIVE_ACCEL)), 0.0)
        s += v
    return np.array(out)


def driving_path(rng: np.random.Generator, road: Road, arc: np.ndarray, conf: dict) -> np.ndarray:
    """Camera-to-road poses (N, 4, 4) at arc lengths ``arc`` of the car's rear axle, which follows the right
    lane (a kinematic car: the body points along the path at its rear axle): the camera ``camera_ahead_m``
    metres in front of that axle, so that in a turn it also moves sideways, as a real car's camera does (KITTI's
    in its turns: up to 15 degrees off its optical axis); mounted at ``camera_mount_deg`` (yaw, pitch) to the
    car's heading; the car pitching with its acceleration (PITCH_PER_ACCEL_DEG) and vibrating (VIBRATION_DEG);
    plus the slow jitter of ``jittered_pose``."""
    mount_yaw, mount_pitch = (np.deg2rad(float(a)) for a in conf.get("camera_mount_deg", (0.0, 0.0)))
    ahead = float(conf.get("camera_ahead_m", 0.0))
    accel = np.gradient(np.gradient(arc))
    phase = rng.uniform(0, 2 * np.pi, 3)
    vibration, state = np.zeros((len(arc), 2)), np.zeros(2)
    for t in range(len(arc)):
        state = 0.5 * state + rng.normal(0.0, np.deg2rad(VIBRATION_DEG), 2)
        vibration[t] = state
    # rot_x: a positive pitch is nose up, so the car's nose dips when it brakes
    pitch = mount_pitch + vibration[:, 0] + np.deg2rad(PITCH_PER_ACCEL_DEG) * accel
    return np.array(
        [
            jittered_pose(road, s, t, phase, pitch=pitch[t], roll=vibration[t, 1], yaw=mount_yaw, ahead=ahead)
            for t, s in enumerate(arc)
        ]
    )


def sequence_path(conf: dict, sequence: str):
    """The random generator, road, camera-to-road poses (N, 4, 4) and the arc-length range the scene must cover
    of one sequence: the camera motion of ``generate_sequence``, without rendering."""
    N = int(conf["num_frames"])
    speed = float(conf.get("speed", 1.0))
    driving = conf.get("speed_profile", "constant") == "driving"
    rng = np.random.default_rng(sequence_seed(int(conf.get("seed", 0)), sequence))
    reach = N * (float(conf.get("max_speed", 1.5)) if driving else speed)
    road = make_road(
        rng,
        length=reach * 1.4 + 150.0,
        turn_radius=tuple(conf.get("turn_radius_m", TURN_RADIUS_M)),
        alternate_turns=bool(conf.get("alternate_turns", False)),
    )
    s0 = 20.0
    if driving:
        arc = driving_arc_lengths(rng, road, N, conf, s0)
        return rng, road, driving_path(rng, road, arc, conf), (s0, max(arc[-1], s0) + 30.0)
    return rng, road, camera_path(rng, road, N, speed, s0), (s0, s0 + N * speed * 1.3)


def jittered_pose(
    road: Road, s: float, t: int, phase, pitch: float = 0.0, roll: float = 0.0, yaw: float = 0.0, ahead: float = 0.0
):
    """Camera-to-road pose (4, 4) of frame ``t`` at arc length ``s`` (metres) in the right lane, ``ahead`` metres
    along the road's heading there: the road's heading, the slow pitch / roll / yaw jitter of phases ``phase``
    (radians), plus ``pitch``, ``roll``, ``yaw`` (radians)."""
    pos, psi = road.at(s)
    T = np.eye(4)
    p = np.deg2rad(0.4) * np.sin(0.31 * t + phase[0]) + pitch
    r = np.deg2rad(0.3) * np.sin(0.23 * t + phase[1]) + roll
    y = np.deg2rad(0.5) * np.sin(0.17 * t + phase[2]) + yaw
    T[:3, :3] = rot_y(float(psi) + y) @ rot_x(p) @ rot_z(r)
    T[:3, 3] = pos + LANE * right_dir(psi) + ahead * forward_dir(psi)
    return T


def camera_path(rng: np.random.Generator, road: Road, num_frames: int, speed: float, s0: float) -> np.ndarray:
    """Camera-to-road poses (N, 4, 4): right lane, speed varying with curvature, small pitch/roll/yaw jitter
    (``speed_profile: constant``, the default)."""
    curvature = np.abs(np.gradient(road.psi, road.s))
    s = s0
    poses = []
    phase = rng.uniform(0, 2 * np.pi, 3)
    for t in range(num_frames):
        poses.append(jittered_pose(road, s, t, phase))
        k = float(np.interp(s, road.s, curvature))
        v = speed * (1.0 + 0.12 * np.sin(0.07 * t + phase[0])) / (1.0 + 12.0 * k)
        s += v
    return np.array(poses)


# ------------------------------------------------------------------------------------------------- scene
@dataclass
class Rect:
    """A planar rectangle o + u a + v b, 0 <= u <= A, 0 <= v <= B (road frame, metres).

    ``normal`` points to the side it is seen from. ``tex`` says whether the texture is indexed by the local
    (u, v) or by the ground position (x, z). ``obj`` is -1 for static surfaces, else a moving-object id.
    """

    o: np.ndarray
    a: np.ndarray
    b: np.ndarray
    A: float
    B: float
    normal: np.ndarray
    material: int
    seed: int
    color: np.ndarray
    specular: bool = False
    tex: int = TEX_LOCAL
    obj: int = -1
    u0: float = 0.0  # texture coordinate offset along a (for road markings: arc length)


def box_faces(center, psi, size, material, seed, color, specular, obj=-1, top=True):
    """The 4 vertical faces (and the top) of a box of size (length, width, height) standing on the ground.

    ``center`` is the ground point under the box centre; the box is aligned with heading ``psi``.
    """
    L, W, Hh = size
    f, r, up = forward_dir(np.float64(psi)), right_dir(np.float64(psi)), np.array([0.0, -1.0, 0.0])
    c = np.asarray(center, dtype=np.float64)
    faces = []
    base = c - f * L / 2 - r * W / 2  # rear-left corner on the ground
    corners = [base, base + f * L, base + f * L + r * W, base + r * W]
    axes = [f, r, -f, -r]
    lengths = [L, W, L, W]
    for k in range(4):
        a = axes[k]
        normal = np.cross(up, a)  # outward for counter-clockwise seen from above (y down)
        faces.append(
            Rect(corners[k], a, up, lengths[k], Hh, -normal, material, seed + k, color, specular, TEX_LOCAL, obj)
        )
    if top:
        o = base + up * Hh
        faces.append(Rect(o, f, r, L, W, up.copy(), material, seed + 7, color, specular, TEX_LOCAL, obj))
    return faces


PALETTE_FACADE = np.array(
    [
        [0.75, 0.68, 0.55],
        [0.62, 0.45, 0.38],
        [0.80, 0.78, 0.72],
        [0.55, 0.58, 0.62],
        [0.70, 0.60, 0.45],
        [0.50, 0.42, 0.36],
        [0.85, 0.80, 0.65],
    ]
)
PALETTE_CAR = np.array(
    [
        [0.7, 0.1, 0.1],
        [0.1, 0.2, 0.6],
        [0.85, 0.85, 0.85],
        [0.15, 0.15, 0.15],
        [0.5, 0.5, 0.55],
        [0.1, 0.45, 0.2],
        [0.8, 0.6, 0.1],
    ]
)


def make_scene(rng: np.random.Generator, road: Road, s_min: float, s_max: float, conf: dict):
    """Static rectangles along the road between arc lengths s_min and s_max, and the moving cars."""
    rects: list[Rect] = []
    seed = int(rng.integers(1 << 30))
    # ground plane (pavement / verge) and road strips
    lo = road.pos.min(0) - 120.0
    hi = road.pos.max(0) + 120.0
    rects.append(
        Rect(
            np.array([lo[0], CAMERA_HEIGHT, lo[2]]),
            np.array([1.0, 0, 0]),
            np.array([0, 0, 1.0]),
            hi[0] - lo[0],
            hi[2] - lo[2],
            np.array([0, -1.0, 0]),
            GROUND,
            seed,
            np.array([0.55, 0.53, 0.5]),
            tex=TEX_GROUND,
        )
    )
    strip = 2.0
    for s in np.arange(max(road.s[0], s_min - 10), min(road.s[-1], s_max + 60) - strip, strip):
        p, psi = road.at(s)
        f, r = forward_dir(psi), right_dir(psi)
        o = p - r * ROAD_HALF + np.array([0, CAMERA_HEIGHT - 0.003, 0])
        rects.append(
            Rect(
                o,
                f,
                r,
                strip + 0.35,
                2 * ROAD_HALF,
                np.array([0, -1.0, 0]),
                ROAD,
                seed + 1,
                np.array([0.45, 0.45, 0.46]),
                tex=TEX_GROUND,
                u0=float(s),
            )
        )
    # facades on both sides
    for side in (-1.0, 1.0):
        s = s_min - 20.0
        while s < s_max + 60.0:
            width = rng.uniform(7.0, 20.0)
            s1 = s + width
            if s1 > road.s[-1]:
                break
            setback = ROAD_HALF + rng.uniform(2.0, 5.0)
            p0, psi0 = road.at(s)
            p1, psi1 = road.at(s1)
            q0 = p0 + side * setback * right_dir(psi0)
            q1 = p1 + side * setback * right_dir(psi1)
            a = q1 - q0
            A = float(np.linalg.norm(a))
            a = a / A
            height = rng.uniform(6.0, 16.0)
            up = np.array([0, -1.0, 0])
            normal = -side * np.cross(up, a)  # facing the road
            normal = normal if np.dot(normal, (p0 + p1) / 2 - q0) > 0 else -normal
            color = PALETTE_FACADE[rng.integers(len(PALETTE_FACADE))] * rng.uniform(0.85, 1.1)
            o = q0 + np.array([0, CAMERA_HEIGHT + 0.05, 0])
            fseed = int(rng.integers(1 << 30))
            rects.append(Rect(o, a, up, A, height + 0.05, normal, FACADE, fseed, color, specular=True))
            # side walls, seen through the gaps between buildings
            depth_dir = -normal
            for q, sgn in ((o, -1.0), (o + a * A, 1.0)):
                rects.append(Rect(q, depth_dir, up, 12.0, height + 0.05, sgn * a, FACADE, fseed + 11, color * 0.9))
            s = s1 + rng.uniform(0.0, 8.0) * (rng.random() < 0.6)
    if conf.get("occlusions", True):
        for side in (-1.0, 1.0):
            s = s_min + rng.uniform(3, 10)
            while s < s_max + 40:
                p, psi = road.at(s)
                if rng.random() < 0.65:
                    c = p + side * (ROAD_HALF + 1.0) * right_dir(psi) + np.array([0, CAMERA_HEIGHT, 0])
                    color = PALETTE_CAR[rng.integers(len(PALETTE_CAR))]
                    rects += box_faces(
                        c,
                        psi + rng.normal(0, 0.03),
                        (4.2, 1.8, 1.5),
                        CAR,
                        int(rng.integers(1 << 30)),
                        color,
                        specular=True,
                    )
                    s += rng.uniform(5.0, 9.0)
                else:
                    c = p + side * (ROAD_HALF + 0.6) * right_dir(psi) + np.array([0, CAMERA_HEIGHT, 0])
                    rects += box_faces(
                        c,
                        psi,
                        (0.25, 0.25, rng.uniform(3.0, 5.0)),
                        POLE,
                        int(rng.integers(1 << 30)),
                        np.array([0.45, 0.45, 0.42]),
                        specular=False,
                        top=False,
                    )
                    s += rng.uniform(6.0, 14.0)
    movers = []
    if conf.get("moving_objects", True):
        for k in range(int(rng.integers(2, 4))):
            oncoming = rng.random() < 0.6
            movers.append(
                dict(
                    s0=float(s_min + rng.uniform(25.0, 60.0) + 25.0 * k)
                    if oncoming
                    else float(s_min + rng.uniform(8.0, 20.0) + 12 * k),
                    v=-rng.uniform(0.6, 1.3) if oncoming else rng.uniform(0.9, 1.3),
                    lateral=-LANE if oncoming else LANE,
                    color=PALETTE_CAR[rng.integers(len(PALETTE_CAR))],
                    seed=int(rng.integers(1 << 30)),
                    oncoming=oncoming,
                )
            )
    return rects, movers


def mover_rects(road: Road, movers: list[dict], t: int, speed: float) -> list[Rect]:
    out = []
    for k, m in enumerate(movers):
        s = m["s0"] + m["v"] * speed * t
        s = float(np.clip(s, road.s[0], road.s[-1]))
        p, psi = road.at(s)
        heading = float(psi) + (np.pi if m["oncoming"] else 0.0)
        c = p + m["lateral"] * right_dir(psi) + np.array([0, CAMERA_HEIGHT, 0])
        out += box_faces(c, heading, (4.4, 1.8, 1.5), CAR, m["seed"], m["color"], specular=True, obj=k)
    return out


# --------------------------------------------------------------------------------------------- texturing
def _hash(ix, iy, seed):
    """Integer lattice hash -> float in [0, 1). ix, iy int64 arrays, seed int64 array or int."""
    x = ix.astype(np.int64) * 374761393 + iy.astype(np.int64) * 668265263 + np.asarray(seed, np.int64) * 1442695041
    x = (x & 0xFFFFFFFF).astype(np.uint32)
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
    amp, freq = 1.0, base_freq
    for k in range(octaves):
        w = amp * np.clip(2.0 - 4.0 * freq * footprint, 0.0, 1.0)  # full below 0.25 cycles/px, gone at 0.5
        total += w * value_noise(u * freq + 17.3 * k, v * freq - 9.1 * k, seed + 101 * k)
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
    cx = radius + (1 - 2 * radius) * _hash(iu, iv, seed + 2)
    cy = radius + (1 - 2 * radius) * _hash(iu, iv, seed + 3)
    sign = np.where(_hash(iu, iv, seed + 4) < 0.5, -1.0, 1.0) * (0.5 + 0.5 * _hash(iu, iv, seed + 5))
    dist = np.hypot(u * freq - cu - cx, v * freq - cv - cy)
    edge = np.maximum(footprint * freq, 1e-3)  # a pixel, in cells
    disc = np.clip((radius - dist) / edge + 0.5, 0.0, 1.0)
    fade = np.clip(radius / edge - 1.0, 0.0, 1.0)  # gone when the radius is under a pixel
    return present * sign * disc * fade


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
        n = np.cross(a, b)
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


# ---------------------------------------------------------------------------------------------- sequence
def generate_sequence(out_root, sequence: str, conf: dict, log=None) -> None:
    """Render one sequence into ``out_root`` (KITTI odometry layout); written to a temporary folder first
    and renamed when complete, so an interrupted run leaves nothing that looks finished."""
    from tqdm import tqdm

    log = log or get_logger()
    out_root = Path(out_root)
    W, H, N = int(conf["width"]), int(conf["height"]), int(conf["num_frames"])
    speed = float(conf.get("speed", 1.0))
    K = intrinsics(W, H)
    rng, road, poses, (s_min, s_max) = sequence_path(conf, sequence)
    rects, movers = make_scene(rng, road, s_min, s_max, conf)
    # exposure: mean-reverting log-gain random walk
    gains = np.ones(N)
    if conf.get("exposure_changes", True):
        g = 0.0
        for t in range(N):
            g = 0.85 * g + rng.normal(0, 0.06)
            gains[t] = float(np.exp(np.clip(g, -0.3, 0.3)))
    vig = vignette(W, H, K) if conf.get("vignetting", True) else None
    noise_rng = np.random.default_rng(sequence_seed(int(conf.get("seed", 0)) + 1, sequence))
    seq_dir = out_root / "sequences" / sequence
    tmp = temporary_path(out_root / "sequences" / f".{sequence}")  # a folder of its own per run
    pose_tmp = temporary_path(out_root / "poses" / f".{sequence}.txt")
    try:
        for sub in ("image_2", "image_3", "depth_2"):
            (tmp / sub).mkdir(parents=True)
        world_from_road = np.linalg.inv(poses[0])
        stereo_offset = np.eye(4)
        stereo_offset[0, 3] = BASELINE
        static_bounds = rect_bounds(rects)
        for t in tqdm(range(N), desc=f"render {sequence}", disable=None, mininterval=2.0):
            moving = mover_rects(road, movers, t, speed)
            scene = rects + moving
            bounds = tuple(np.concatenate(pair) for pair in zip(static_bounds, rect_bounds(moving)))
            left, depth, _ = render(scene, poses[t], K, W, H, conf, bounds)
            right, _, _ = render(scene, poses[t] @ stereo_offset, K, W, H, conf, bounds)
            name = f"{t:06d}.png"
            for sub, rad in (("image_2", left), ("image_3", right)):
                img = to_uint8(rad, gains[t], vig, float(conf.get("noise_std", 0.0)), noise_rng)
                cv2.imwrite(str(tmp / sub / name), img[..., ::-1])
            write_depth_png(tmp / "depth_2" / name, depth)
            if t % 20 == 0:
                log.info("sequence %s: rendered frame %d/%d", sequence, t + 1, N)
        P0 = np.hstack([K, np.zeros((3, 1))])
        P1 = np.hstack([K, K @ np.array([[-BASELINE], [0.0], [0.0]])])
        with open(tmp / "calib.txt", "w") as f:
            for name, P in (("P0", P0), ("P1", P1), ("P2", P0), ("P3", P1)):
                f.write(f"{name}: " + " ".join(f"{v:.12e}" for v in P.reshape(-1)) + "\n")
        np.savetxt(tmp / "times.txt", np.arange(N) * 0.1, fmt="%.6e")
        (tmp / "generator.json").write_text(
            json.dumps(
                dict(conf=conf, sequence=sequence, gains=gains.tolist(), num_moving_objects=len(movers)), indent=1
            )
        )
        (out_root / "poses").mkdir(parents=True, exist_ok=True)
        write_poses_file(pose_tmp, world_from_road @ poses)
        if seq_dir.exists():
            shutil.rmtree(seq_dir)
        os.replace(tmp, seq_dir)
        os.replace(pose_tmp, out_root / "poses" / f"{sequence}.txt")
    except BaseException:
        remove_quietly(tmp)
        remove_quietly(pose_tmp)
        raise
    log.info("sequence %s: %d frames of %dx%d written to %s", sequence, N, W, H, seq_dir)


def write_preview(out_png, root, sequence: str, frames=(0, 1, 2)) -> None:
    """A picture of a few generated frames (left image) next to their depth (inverse-depth colour map)."""
    from preprocess.data.sequence import read_depth_png, read_image

    root = Path(root)
    rows = []
    for t in frames:
        img = read_image(root / "sequences" / sequence / "image_2" / f"{t:06d}.png")
        d = read_depth_png(root / "sequences" / sequence / "depth_2" / f"{t:06d}.png")
        inv = np.where(d > 0, 1.0 / np.maximum(d, 1e-3), 0)
        scale = np.percentile(inv[d > 0], 99) if (d > 0).any() else 1.0
        vis = cv2.applyColorMap(np.clip(inv / scale * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_MAGMA)
        vis[d == 0] = 0
        rows.append(np.hstack([img, vis]))
    out = np.vstack(rows)
    with atomic_output(out_png, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), out):
            raise DataError(out_png, "could not write the preview image")


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description="Render embedded KITTI-like sequences (synthetic format).")
    p.add_argument("--root", type=Path, required=True, help="dataset root to write (KITTI odometry layout)")
    p.add_argument("--sequence", required=True, help="sequence name, e.g. 00")
    p.add_argument("--conf", help="generator settings as JSON (the manifest's synthetic block); needed to render")
    p.add_argument("--preview", type=Path, help="also write this preview PNG of the first frames")
    p.add_argument("--preview-only", action="store_true", help="only write --preview of a rendered sequence")
    args = p.parse_args(argv)
    if args.preview_only and not args.preview:
        p.error("--preview-only needs --preview")
    if not args.preview_only and args.conf is None:
        p.error("--conf is required to render a sequence")
    check_output_paths(args.root, args.preview)
    if not args.preview_only:
        generate_sequence(args.root, args.sequence, parse_conf_json(args.conf))
    if args.preview:
        write_preview(args.preview, args.root, args.sequence)


if __name__ == "__main__":
    main()
