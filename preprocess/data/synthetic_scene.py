"""The embedded generator's world: the road, the car-like camera path along it (speeds, turns, jitter) and the
scene of planar rectangles beside it (facades, parked cars, poles, moving cars). Road frame: x right, y down,
z forward, metres; poses camera-to-road (4, 4).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

CAMERA_HEIGHT = 1.65  # metres above the ground (ground plane y = +CAMERA_HEIGHT in the road frame)
BASELINE = 0.54  # metres, KITTI-like stereo baseline
KITTI_FX, KITTI_W = 718.856, 1241  # focal length scales with the image width
ROAD_HALF = 4.0  # road half width, metres
LANE = 1.75  # camera lateral offset from the centreline (right lane)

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
