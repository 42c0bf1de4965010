"""Write one synthetic KITTI-odometry sequence in the real on-disk layout.

``sequences/XX/{image_2,image_3}/%06d.png``, ``sequences/XX/velodyne/%06d.bin`` (float32 x, y,
z, intensity), ``sequences/XX/calib.txt`` (P0..P3, Tr), ``sequences/XX/times.txt``,
``poses/XX.txt`` (``T_w_cam0`` with w = cam0 of frame 0, 12 floats a line).

The rendered sensors follow the calibration exactly as written (values parsed back from the
text): ``T_cam0_velo = Tr``; camera i is the pure translation ``T_i`` of the protocol,
``tz = P[2,3]``, ``tx = (P[0,3] - cx tz) / fx``, ``ty = (P[1,3] - cy tz) / fy``, so that
``T_cami_velo = T_i @ Tr`` and ``K_i = P_i[:3, :3]``. The velodyne sits 1.73 m above the road.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .. import exact
from ..geometry import rng_for, se3_inverse
from ..safewrite import atomic_text
from .camera import random_lighting, render
from .lidar import LidarModel, scan
from .route import make_trajectory
from .scene import build_scene

VELO_HEIGHT = 1.73
FRAME_DT = 0.1036  # s, as KITTI's ~9.65 Hz


@dataclass(frozen=True)
class KittiCalib:
    """One calibration family of KITTI odometry: image size, P0..P3 (3x4) and Tr (3x4)."""

    width: int
    height: int
    P: tuple[np.ndarray, ...]
    Tr: np.ndarray


def _family(seq: str) -> dict:
    n = int(seq)
    if n <= 2:
        return dict(wh=(1241, 376), f=718.856, c=(607.1928, 185.2157),
                    cols=[(0, 0, 0), (-386.1448, 0, 0), (45.38225, -0.1130887, 0.003779761),
                          (-337.2877, 2.369057, 0.004915215)],
                    Tr=[[4.276802e-04, -9.999672e-01, -8.084492e-03, -1.198460e-02],
                        [-7.210626e-03, 8.081198e-03, -9.999413e-01, -5.403985e-02],
                        [9.999739e-01, 4.859486e-04, -7.206934e-03, -2.921968e-01]])
    if n == 3:
        return dict(wh=(1242, 375), f=721.5377, c=(609.5593, 172.854),
                    cols=[(0, 0, 0), (-387.5744, 0, 0), (44.85728, 0.2163791, 0.002745884),
                          (-339.5242, 2.199936, 0.002729905)],
                    Tr=[[2.347737e-04, -9.999442e-01, -1.056348e-02, -2.796817e-03],
                        [1.044941e-02, 1.056535e-02, -9.998896e-01, -7.510879e-02],
                        [9.999454e-01, 1.243654e-04, 1.045130e-02, -2.721328e-01]])
    return dict(wh=(1226, 370), f=707.0912, c=(601.8873, 183.1104),
                cols=[(0, 0, 0), (-379.7842, 0, 0), (46.88783, 0.1178601, 0.006203223),
                      (-333.4597, 1.930130, 0.003318498)],
                Tr=[[-1.857739e-03, -9.999659e-01, -8.039975e-03, -4.784030e-03],
                    [-6.481466e-03, 8.051860e-03, -9.999466e-01, -7.337429e-02],
                    [9.999773e-01, -1.805529e-03, -6.496204e-03, -3.339968e-01]])


def _fmt(M: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(M).ravel())


def calib_text(seq: str) -> str:
    """The ``calib.txt`` of sequence ``seq`` (KITTI's values of that sequence's family; the Tr
    rotation re-orthonormalised so that it is an exact rotation)."""
    fam = _family(seq)
    f, (cx, cy) = fam["f"], fam["c"]
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    lines = []
    for i, col in enumerate(fam["cols"]):
        lines.append(f"P{i}: " + _fmt(np.c_[K, col]))
    Tr = np.array(fam["Tr"])
    Tr[:, :3] = exact.quaternion_to_matrix(exact.matrix_to_quaternion(Tr[:, :3]))
    lines.append("Tr: " + _fmt(Tr))
    return "\n".join(lines) + "\n"


def parse_calib(text: str) -> KittiCalib:
    """Parse ``calib.txt`` text into P0..P3 and Tr (image size from the sequence family)."""
    vals = {}
    for line in text.strip().splitlines():
        key, rest = line.split(":", 1)
        vals[key] = np.array([float(v) for v in rest.split()]).reshape(3, 4)
    return KittiCalib(0, 0, tuple(vals[f"P{i}"] for i in range(4)), vals["Tr"])


def camera_offset(P: np.ndarray) -> np.ndarray:
    """The protocol's ``T_i`` (4x4 translation, cam0 to cam i) from a 3x4 projection ``P_i``."""
    fx, fy, cx, cy = P[0, 0], P[1, 1], P[0, 2], P[1, 2]
    tz = P[2, 3]
    T = np.eye(4)
    T[:3, 3] = [(P[0, 3] - cx * tz) / fx, (P[1, 3] - cy * tz) / fy, tz]
    return T


@dataclass
class SequenceSetup:
    """Everything a sequence's frames are rendered from (rebuilt identically from the seed)."""

    scene: object
    traj: object
    light: object
    times: np.ndarray
    calib: KittiCalib
    text: str
    Tr: np.ndarray
    offsets: list

    def T_map_velo(self, k: int) -> np.ndarray:
        lift = np.eye(4)
        lift[2, 3] = VELO_HEIGHT
        return exact.compose(self.traj.pose(float(self.times[k])), lift)

    def T_map_cam(self, k: int, cam: int) -> np.ndarray:
        """Pose of camera ``cam`` (0..3) at frame k: ``T_map_velo inv(Tr) inv(T_i)``."""
        return exact.compose(self.T_map_velo(k), se3_inverse(self.Tr),
                             se3_inverse(self.offsets[cam]))


def setup_sequence(seq: str, n_frames: int, seed: int) -> SequenceSetup:
    """Scene, trajectory, lighting, timestamps and calibration of sequence ``seq``."""
    fam = _family(seq)
    text = calib_text(seq)
    calib = parse_calib(text)
    calib = KittiCalib(fam["wh"][0], fam["wh"][1], calib.P, calib.Tr)
    scene_rng = rng_for(seed, f"kitti/{seq}", "scene")
    route_len = n_frames * FRAME_DT * 11.0
    scene = build_scene(int(scene_rng.integers(1 << 62)), n_streets=int(np.clip(
        3 + route_len // 250, 3, 6)))
    traj = make_trajectory(scene_rng, scene.city, n_frames * FRAME_DT + 1.0,
                           v_max=float(scene_rng.uniform(8.5, 11.0)))
    light = random_lighting(scene_rng, night=False)
    times = np.arange(n_frames) * FRAME_DT + rng_for(seed, f"kitti/{seq}", "times").normal(
        0, 2e-4, n_frames).cumsum() * (np.arange(n_frames) > 0)
    return SequenceSetup(scene, traj, light, times, calib, text,
                         np.vstack([calib.Tr, [0, 0, 0, 1]]),
                         [camera_offset(P) for P in calib.P])


def write_sequence(root: Path, seq: str, n_frames: int, seed: int, lidar: LidarModel,
                   ids_root: Path | None = None, progress=None, frames: range | None = None
                   ) -> list[str]:
    """Generate and write sequence ``seq`` (``n_frames`` frames) under ``root``; return the
    frames' lines of ``poses/XX.txt``.

    ``frames``: write only these frames (default: all); every frame is drawn from its own seed
    and the sequence's setup, so a sequence written in parts is byte-identical to one written
    whole. The part with frame 0 also writes ``calib.txt`` and ``times.txt``; ``poses/XX.txt``
    is written only without ``frames`` (the caller of the parts joins their lines).

    ``ids_root`` (optional, test use): also write per-pixel object ids
    ``ids_root/sequences/XX/image_{2,3}/%06d.png`` (uint16) and per-point object ids
    ``ids_root/sequences/XX/velodyne/%06d.npy`` (uint16), aligned with the written files.
    """
    st = setup_sequence(seq, n_frames, seed)
    scene, calib, text, times, light = st.scene, st.calib, st.text, st.times, st.light
    width, height = calib.width, calib.height
    if len(scene.obj_class) >= 1 << 16:
        raise ValueError("too many objects for uint16 object ids")
    seq_dir = root / "sequences" / seq
    for sub in ("image_2", "image_3", "velodyne"):
        (seq_dir / sub).mkdir(parents=True, exist_ok=True)
    whole = frames is None
    frames = range(n_frames) if whole else frames
    if frames and not (0 <= frames[0] and frames[-1] < n_frames):
        raise ValueError(f"frames {frames} outside the {n_frames} frames of sequence {seq}")
    if frames and frames[0] == 0:
        (seq_dir / "calib.txt").write_text(text)
        (seq_dir / "times.txt").write_text("".join(f"{t:e}\n" for t in times))
    if ids_root is not None:
        for sub in ("image_2", "image_3", "velodyne"):
            (ids_root / "sequences" / seq / sub).mkdir(parents=True, exist_ok=True)

    poses = []
    T_cam0first_map = se3_inverse(st.T_map_cam(0, 0))
    for k in frames:
        T_map_velo = st.T_map_velo(k)
        poses.append(_fmt_pose(exact.compose(T_cam0first_map, st.T_map_cam(k, 0))))
        name = f"{k:06d}"
        pts = scan(scene, T_map_velo, lidar, rng_for(seed, f"kitti/{seq}/{name}", "velodyne"))
        cloud = np.c_[pts["points"], np.round(pts["intensity"] * 100) / 100].astype(np.float32)
        cloud.tofile(seq_dir / "velodyne" / f"{name}.bin")
        for cam in (2, 3):
            T_map_cam = st.T_map_cam(k, cam)
            K = calib.P[cam][:, :3]
            rng = rng_for(seed, f"kitti/{seq}/{name}", f"image_{cam}")
            rgb, ids = render(scene, K, width, height, T_map_cam, light, rng)
            cv2.imwrite(str(seq_dir / f"image_{cam}" / f"{name}.png"), rgb[:, :, ::-1])
            if ids_root is not None:
                cv2.imwrite(str(ids_root / "sequences" / seq / f"image_{cam}" / f"{name}.png"),
                            ids.astype(np.uint16))
        if ids_root is not None:
            np.save(ids_root / "sequences" / seq / "velodyne" / f"{name}.npy",
                    pts["obj"].astype(np.uint16))
        if progress is not None:
            progress.update(1)
    if whole:
        (root / "poses").mkdir(parents=True, exist_ok=True)
        atomic_text(root / "poses" / f"{seq}.txt", "".join(poses))
    return poses


def _fmt_pose(T: np.ndarray) -> str:
    return " ".join(f"{v:e}" for v in T[:3].ravel()) + "\n"
