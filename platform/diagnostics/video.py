"""An evaluation episode as an mp4 (an MLflow artifact): the env's frames, and beside them, when
the observation has a haptic window, the magnitude of the newest force sample over the episode."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

FPS = 20            # the peg tasks' control rate: the video plays in real time
PANEL_WIDTH = 200   # pixels of the haptic plot beside each frame


def force_magnitude(obs: dict) -> float | None:
    """|F| (N) of the newest sample in the haptic window; None without haptics."""
    haptics = obs.get("haptics")
    return None if haptics is None else float(np.linalg.norm(haptics[-1, :3]))


def haptic_panel(forces: list[float], height: int, episode_length: int) -> np.ndarray:
    """The force so far as a line over the whole episode's width, scaled to its maximum (at least 1 N)."""
    import cv2

    panel = np.full((height, PANEL_WIDTH, 3), 20, np.uint8)
    top, bottom, left, right = 30, height - 12, 8, PANEL_WIDTH - 8
    cv2.rectangle(panel, (left, top), (right, bottom), (70, 70, 70), 1)
    peak = max(1.0, max(forces))
    xs = left + (right - left) * np.arange(len(forces)) / max(1, episode_length - 1)
    ys = bottom - (bottom - top) * np.asarray(forces) / peak
    points = np.stack([xs, ys], 1).round().astype(np.int32)
    cv2.polylines(panel, [points], False, (60, 160, 255), 1, cv2.LINE_AA)
    cv2.putText(panel, f"|F| {forces[-1]:6.1f} N", (left, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (230, 230, 230), 1, cv2.LINE_AA)
    cv2.putText(panel, f"max {peak:.0f}", (right - 62, top + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (150, 150, 150), 1, cv2.LINE_AA)
    return panel


class EpisodeVideo:
    """Collects one episode's frames (``add`` after the reset and after every step)."""

    def __init__(self, episode_length: int):
        self.episode_length, self.frames, self.forces = episode_length, [], []
        self.seconds = 0.0  # what filming costs: rendering, drawing, encoding

    def add(self, env, obs: dict) -> None:
        """The env's frame now (``env.render()``, rgb_array) and the observation it goes with."""
        tick = time.perf_counter()
        frame = np.ascontiguousarray(np.asarray(env.render())[..., :3], dtype=np.uint8)
        force = force_magnitude(obs)
        if force is not None:
            self.forces.append(force)
            frame = np.concatenate([frame, haptic_panel(self.forces, frame.shape[0], self.episode_length)], 1)
        self.frames.append(frame)
        self.seconds += time.perf_counter() - tick

    def write(self, path: Path) -> Path:
        """H.264 (yuv420p, so browsers play it), through imageio's bundled ffmpeg."""
        import imageio.v2 as imageio

        tick = time.perf_counter()
        with imageio.get_writer(path, fps=FPS, codec="libx264", pixelformat="yuv420p", quality=6,
                                macro_block_size=8, ffmpeg_log_level="error") as writer:
            for frame in self.frames:
                writer.append_data(frame)
        self.seconds += time.perf_counter() - tick
        return path
