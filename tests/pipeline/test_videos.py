"""Episode videos: which episodes, the count setting, and one small MuJoCo replay encoded as
MP4 and shown in the report (skipped only where no OpenGL backend or encoder exists)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from safechem_core.errors import ConfigError, RenderUnavailable
from safechem_core.pipeline.runner import StepOut, run_episodes
from safechem_core.pipeline.videos import (
    VIDEOS_ENV,
    episode_videos,
    pick_episodes,
    videos_per_outcome,
)


def test_pick_episodes_takes_the_first_of_each_outcome() -> None:
    outcomes = {f"demo_{i}": (i % 3 == 0, "", i) for i in range(7)}  # 0, 3, 6 succeed
    assert pick_episodes(outcomes, 2) == ["demo_0", "demo_3", "demo_1", "demo_2"]
    assert pick_episodes(outcomes, 0) == []


def test_videos_per_outcome_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(VIDEOS_ENV, raising=False)
    assert videos_per_outcome() == 2
    monkeypatch.setenv(VIDEOS_ENV, "0")
    assert videos_per_outcome() == 0
    monkeypatch.setenv(VIDEOS_ENV, "lots")
    with pytest.raises(ConfigError, match=rf"{VIDEOS_ENV}='lots'.*Fix"):
        videos_per_outcome()


@pytest.mark.usefixtures("host")
def test_toy_rollouts_say_why_they_have_no_video(tmp_path: Path) -> None:
    pytest.importorskip("imageio_ffmpeg")
    from safechem_core.pipeline.config import PipelineConfig
    from safechem_core.pipeline.report import build_report
    from safechem_core.pipeline.rollouts import collect_rollouts
    from safechem_core.pipeline.run_dir import RunDir

    cfg = PipelineConfig(rollouts={"n_episodes": 2, "n_envs": 2, "seed": 0})
    collect_rollouts(cfg, "toy", "toy", 3, tmp_path / "rollouts" / "toy" / "toy" / "m3.hdf5")
    page = build_report(RunDir(tmp_path)).read_text(encoding="utf-8")
    assert "toy/toy/m3: no videos (" in page and "does not render" in page


class _Sway:
    """Holds the arm, swaying joint 1 a little (frames that differ), gripper as it is."""

    estimator_s = 0.0

    def reset(self, n_envs: Any = None, mask: Any = None, seeds: Any = None) -> None:
        pass

    def step(self, obs: np.ndarray, state: Any) -> StepOut:
        action = np.concatenate([state.joint_pos, state.finger_pos.sum(axis=1, keepdims=True)], 1)
        action[:, 0] += 0.02 * np.asarray(state.step)
        return StepOut(action)


@pytest.mark.sim
def test_a_mujoco_episode_becomes_an_mp4_in_the_report(tmp_path: Path) -> None:
    """Six control steps: three frames at 25 fps, replayed exactly, inlined in the report."""
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    pytest.importorskip("mujoco")
    import safechem_core as sc
    from safechem_core.pipeline.config import PipelineConfig
    from safechem_core.pipeline.report import build_report
    from safechem_core.pipeline.rollouts import write_rollouts
    from safechem_core.pipeline.run_dir import RunDir

    if "mujoco" not in sc.available("simulator"):
        pytest.skip("the mujoco simulator is not registered")
    env = sc.make_env("mujoco", "lift", n_envs=1, max_episode_steps=6)
    try:
        episodes = run_episodes(env, _Sway(), [11], record=True)
    finally:
        env.close()
    assert episodes[0].length == 6 and not episodes[0].success
    cfg = PipelineConfig(max_episode_steps=6)
    src = tmp_path / "rollouts" / "mujoco" / "lift" / "m2.hdf5"
    write_rollouts(src, episodes, cfg, "mujoco", "lift", 2, None)
    try:
        videos = episode_videos(src, tmp_path / "v", per_outcome=1)
    except RenderUnavailable as exc:  # no EGL / OSMesa on this machine
        pytest.skip(f"MuJoCo cannot render offscreen here: {exc}")
    assert [v.demo for v in videos] == ["demo_0"] and videos[0].replay_error <= 1e-6
    reader = ffmpeg.read_frames(str(videos[0].path))
    meta = reader.__next__()
    frames = list(reader)
    assert meta["size"] == (320, 240) and meta["fps"] == 25 and len(frames) == 3
    page = build_report(RunDir(tmp_path)).read_text(encoding="utf-8")
    assert page.count('<video controls loop muted playsinline src="data:video/mp4;base64,') == 1
    assert "mujoco/lift/m2 demo_0: failed (no success), seed 11, 6 steps" in page
    assert (tmp_path / "videos" / "mujoco" / "lift" / "m2" / "demo_0.mp4").is_file()
