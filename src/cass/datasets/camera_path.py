"""A smooth, hand-held-like camera path around a scene, for video sequences.

The camera orbits the scene's focus (the centre of its objects) and always looks at it: its
azimuth turns at a rate that drifts slowly, its elevation and distance sway slowly about the
values ``sample_camera`` would draw, and a small, smoothed tremor shakes its position and
its view (a hand holding it). Everything is drawn from one generator, so a path is a pure
function of its seed; frame ``f`` of a sequence is row ``f`` of the path of the sequence's
full length, whatever frames are rendered first.

Ranges (:class:`PathConfig`): the camera's speed along the orbit is drawn in 0.05-0.3 m/s and
its turn rate (the azimuth rate, about the scene's vertical axis) is kept within 5-45 deg/s,
so at a close, high viewpoint the speed can fall below 0.05 m/s; the rate varies by up to
30% over the sequence. Elevation and distance sway over periods of 4-10 s. Tremor: about
2 mm of position and 0.3 deg of view direction, smoothed over about 0.15 s. Over 200 paths
of 60 frames (``benchmarks/camera_paths.py``) the speed between frames is 0.06-0.36 m/s and
the view turns at 3-49 deg/s (1st to 99th percentile; medians 0.175 m/s and 16.5 deg/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from cass.datasets.scene import Scene, SceneConfig, look_at

__all__ = ["PathConfig", "camera_path", "path_speeds"]


@dataclass(frozen=True)
class PathConfig:
    """Ranges of the camera path (metres, seconds, degrees)."""

    fps: float = 30.0
    speed: tuple[float, float] = (0.05, 0.3)  # m/s along the orbit
    turn_rate_deg: tuple[float, float] = (5.0, 45.0)  # deg/s of azimuth
    rate_variation: float = 0.3  # relative drift of the turn rate over a sequence
    elevation_sway_deg: float = 4.0
    distance_sway: float = 0.05  # relative
    tremor_m: float = 0.002
    tremor_deg: float = 0.3
    tremor_smooth_s: float = 0.15


def _slow_wave(rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
    """A smooth wave in [-1, 1] with a random period of 4-10 s and phase."""
    period = rng.uniform(4.0, 10.0)
    return np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi))


def _tremor(rng: np.random.Generator, n: int, sigma: float, smooth_frames: float) -> np.ndarray:
    """``(n, 3)`` smoothed Gaussian noise of standard deviation about ``sigma``."""
    pad = int(4 * smooth_frames) + 1
    raw = rng.normal(0.0, 1.0, (n + 2 * pad, 3))
    smooth = gaussian_filter1d(raw, smooth_frames, axis=0)[pad : pad + n]
    return smooth / max(float(smooth.std()), 1e-9) * sigma if n > 1 else smooth * 0


def camera_path(
    scene: Scene,
    rng: np.random.Generator,
    n: int,
    cfg: PathConfig = PathConfig(),
    scene_cfg: SceneConfig | None = None,
) -> np.ndarray:
    """The camera poses of an ``n``-frame sequence at ``cfg.fps``.

    Args:
        scene: the scene (its ``focus`` is what the camera looks at).
        rng: the path's generator (the path is a pure function of its state).
        n: frames.
        cfg: the path's ranges.
        scene_cfg: the scene's viewpoint ranges (distance, elevation, roll; default
            :class:`SceneConfig()`).

    Returns:
        ``(n, 4, 4)`` T_world_cam (OpenCV camera axes), one per frame.
    """
    scene_cfg = SceneConfig() if scene_cfg is None else scene_cfg
    t = np.arange(n) / cfg.fps
    dist0 = rng.uniform(*scene_cfg.camera_distance)
    lo, hi = scene_cfg.camera_elevation_deg
    elev0 = rng.uniform(lo, hi)
    azim0 = rng.uniform(0, 2 * np.pi)
    radius = dist0 * np.cos(np.deg2rad(elev0))  # of the horizontal orbit
    speed = rng.uniform(*cfg.speed)
    rate = np.clip(np.rad2deg(speed / radius), *cfg.turn_rate_deg)
    rate = np.deg2rad(rate) * rng.choice([-1.0, 1.0])
    rates = rate * (1 + cfg.rate_variation * _slow_wave(rng, t) / 2)
    # keep |rate| within its range after the drift
    rmin, rmax = np.deg2rad(cfg.turn_rate_deg)
    rates = np.sign(rates) * np.clip(np.abs(rates), rmin, rmax)
    azim = azim0 + np.concatenate([[0.0], np.cumsum(rates[:-1]) / cfg.fps])
    elev = np.clip(elev0 + cfg.elevation_sway_deg * _slow_wave(rng, t), lo, hi)
    dist = dist0 * (1 + cfg.distance_sway * _slow_wave(rng, t))
    dist = np.clip(dist, *scene_cfg.camera_distance)
    target0 = scene.focus + np.array([rng.normal(0, 0.04), 0.0, rng.normal(0, 0.04)])
    smooth = cfg.tremor_smooth_s * cfg.fps
    shake = _tremor(rng, n, cfg.tremor_m, smooth)
    look = _tremor(rng, n, 1.0, smooth)  # view tremor, as a shift of the target
    roll0 = rng.uniform(-scene_cfg.camera_roll_deg, scene_cfg.camera_roll_deg)
    roll = roll0 + 0.5 * scene_cfg.camera_roll_deg * _slow_wave(rng, t)
    e = np.deg2rad(elev)
    out = np.empty((n, 4, 4))
    for i in range(n):
        direction = np.array(
            [np.cos(e[i]) * np.sin(azim[i]), np.sin(e[i]), np.cos(e[i]) * np.cos(azim[i])]
        )
        eye = target0 + dist[i] * direction + shake[i]
        target = target0 + look[i] * dist[i] * np.tan(np.deg2rad(cfg.tremor_deg))
        T = look_at(eye, target)
        c, s = np.cos(np.deg2rad(roll[i])), np.sin(np.deg2rad(roll[i]))
        T[:3, :3] = T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        out[i] = T
    return out


def path_speeds(poses: np.ndarray, fps: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) and turn rate of the view direction (deg/s) between consecutive frames.

    Args:
        poses: ``(n, 4, 4)`` T_world_cam.
        fps: frames per second.

    Returns:
        ``(n - 1,)`` speeds and ``(n - 1,)`` turn rates.
    """
    d = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1) * fps
    rel = np.einsum("nji,njk->nik", poses[:-1, :3, :3], poses[1:, :3, :3])
    cos = np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)
    return d, np.rad2deg(np.arccos(cos)) * fps
