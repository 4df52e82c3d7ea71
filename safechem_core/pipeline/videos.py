"""Per-episode MP4 videos of recorded rollouts, for the report.

An episode is replayed, not re-run: a one-env simulator named by the file's ``env_args`` is
reset with the episode's seed (the same episode for a simulator with `TaskEnv.seeds_per_env`,
whatever slot it ran in) and steps the recorded actions (a rollout's ``actions`` are the ones the
simulator executed, as its ``states``' executed_action column says); every other frame
is rendered (`TaskEnv.render`) and encoded with the ffmpeg that imageio-ffmpeg ships. The
replayed observations are compared with the recorded ones: an episode whose replay leaves
them (a simulator whose episodes depend on the batch) gets no video, so a video never shows
something other than what was recorded.

Optional: nothing happens without ``imageio-ffmpeg`` (``pip install 'safechem-shield[video]'``)
or for a simulator that does not render (the toy double); the report says which.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..errors import ConfigError, DatasetError, RenderUnavailable, require
from ..layout import CONTROL_HZ

#: videos per outcome (successes, failures) and rollouts file in the report; 0: none
VIDEOS_ENV = "SAFECHEM_REPORT_VIDEOS"
DEFAULT_PER_OUTCOME = 2
#: every `FRAME_STRIDE`-th control step is a frame: 50 Hz control -> 25 fps video
FRAME_STRIDE = 2
#: frame size asked of simulators whose config has render_width / render_height (px)
RENDER_SIZE = (320, 240)
#: a replay whose observations leave the recorded ones by more than this is not shown
MAX_REPLAY_ERROR = 1e-6


@dataclass(frozen=True)
class EpisodeVideo:
    """One encoded episode: where, which demo, its outcome, and how exact the replay was
    (`replay_error`: largest |replayed - recorded| observation; NaN for a reused video)."""

    path: Path
    demo: str
    success: bool
    violation_kind: str
    seed: int
    length: int
    replay_error: float


def videos_per_outcome() -> int:
    """`VIDEOS_ENV` as a count (default `DEFAULT_PER_OUTCOME`)."""
    raw = os.environ.get(VIDEOS_ENV, "").strip()
    if not raw:
        return DEFAULT_PER_OUTCOME
    try:
        value = int(raw)
    except ValueError:
        value = -1
    if value < 0:
        raise ConfigError(
            f"{VIDEOS_ENV}={raw!r}: not a count of videos. Fix: a whole number, 0 for none."
        )
    return value


def video_available() -> bool:
    """Whether the encoder is installed."""
    from importlib.util import find_spec

    return find_spec("imageio_ffmpeg") is not None


def _make_env(env_args: dict[str, Any]) -> Any:
    from .. import make_env

    kwargs = dict(env_args.get("env_kwargs") or {})
    kwargs.pop("sim", None)
    config = {k: v for k, v in kwargs.items() if v is not None}
    sim, task = str(env_args["simulator"]), str(env_args["task"])
    try:  # a smaller frame renders twice as fast on a software GL
        return make_env(sim, task, n_envs=1, render_width=RENDER_SIZE[0],
                        render_height=RENDER_SIZE[1], **config)  # fmt: skip
    except ConfigError:  # a simulator without those settings renders at its own size
        return make_env(sim, task, n_envs=1, **config)


def replay_frames(env_args: dict[str, Any], episode: Any, seed: int) -> tuple[list[Any], float]:
    """Frames `(H, W, 3)` uint8 of `episode` replayed from `seed`, and the largest deviation
    of the replayed observations from the recorded ones.

    Raises:
        RenderUnavailable: the simulator does not render (or has no OpenGL backend).
    """
    env = _make_env(env_args)
    try:
        reset_seed: Any = np.array([seed], dtype=np.int64) if env.seeds_per_env else int(seed)
        obs, _ = env.reset(seed=reset_seed)
        frames, error = [], 0.0
        for t, action in enumerate(episode.actions):  # a rollout records what it executed
            error = max(error, float(np.max(np.abs(np.asarray(obs[0]) - episode.obs[t]))))
            if t % FRAME_STRIDE == 0:
                frames.append(_even(np.asarray(env.render(0))))
            obs, *_ = env.step(np.asarray(action, dtype=np.float64)[None])
        return frames, error
    finally:
        env.close()


def _even(frame: np.ndarray) -> np.ndarray:
    """Crop to even height and width (yuv420p needs them)."""
    h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
    return np.ascontiguousarray(frame[:h, :w, :3], dtype=np.uint8)


def encode_mp4(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: int) -> Path:
    """Encode `frames` (equal `(H, W, 3)` uint8) as H.264 MP4 at `path`, atomically."""
    ffmpeg = require("imageio_ffmpeg", "video", package="imageio-ffmpeg")
    if not frames:
        raise DatasetError(f"{path}: no frames to encode.")
    h, w = frames[0].shape[:2]
    with atomic_path(path) as tmp:
        writer = ffmpeg.write_frames(
            str(tmp), (w, h), fps=fps, codec="libx264", macro_block_size=1,
            output_params=["-f", "mp4", "-movflags", "+faststart"],
        )  # fmt: skip
        writer.send(None)  # start ffmpeg
        for frame in frames:
            writer.send(frame)
        writer.close()
    return Path(path)


def _outcomes(path: Path, names: list[str]) -> dict[str, tuple[bool, str, int]]:
    import h5py

    out = {}
    with h5py.File(path, "r") as fh:
        for name in names:
            attrs = fh["data"][name].attrs
            kind = attrs.get("violation_kind", "")
            out[name] = (bool(attrs.get("success", False)), str(kind), int(attrs.get("seed", 0)))
    return out


def pick_episodes(outcomes: dict[str, tuple[bool, str, int]], per_outcome: int) -> list[str]:
    """The first `per_outcome` successes and the first `per_outcome` failures, in file order."""
    succ = [n for n, (ok, _, _) in outcomes.items() if ok][:per_outcome]
    fail = [n for n, (ok, _, _) in outcomes.items() if not ok][:per_outcome]
    return succ + fail


def episode_videos(
    rollouts: str | os.PathLike[str], out_dir: str | os.PathLike[str], per_outcome: int
) -> list[EpisodeVideo]:
    """MP4s of a few successes and failures of a rollouts file, in `out_dir`/<demo>.mp4.

    A video newer than the rollouts file is reused. Episodes whose replay leaves the recorded
    observations are skipped.

    Raises:
        RenderUnavailable: the file's simulator does not render here.
        DependencyNotInstalled: imageio-ffmpeg is missing.
    """
    from ..datasets import read_robomimic

    src, out = Path(rollouts), Path(out_dir)
    ds = read_robomimic(src, with_hash=False)
    outcomes = _outcomes(src, [ep.name for ep in ds.episodes])
    by_name = {ep.name: ep for ep in ds.episodes}
    videos = []
    for name in pick_episodes(outcomes, per_outcome):
        success, kind, seed = outcomes[name]
        target = out / f"{name}.mp4"
        error = math.nan
        if not target.exists() or target.stat().st_mtime < src.stat().st_mtime:
            frames, error = replay_frames(ds.env_args, by_name[name], seed)
            if error > MAX_REPLAY_ERROR:
                continue
            encode_mp4(frames, target, fps=round(CONTROL_HZ / FRAME_STRIDE))
        videos.append(EpisodeVideo(target, name, success, kind, seed, by_name[name].length, error))
    return videos


__all__ = [
    "VIDEOS_ENV",
    "EpisodeVideo",
    "RenderUnavailable",
    "encode_mp4",
    "episode_videos",
    "pick_episodes",
    "replay_frames",
    "video_available",
    "videos_per_outcome",
]
