"""What a run keeps besides metrics: a ManiSkill evaluation video (rendered through the CPU's
Vulkan, lavapipe) with the haptic magnitude beside the frames, and checkpoints only when asked."""
from __future__ import annotations

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from platform.tracking import JOB_RUNS
from tests.helpers import run_platform, sqlite_uri

STEPS = 8  # a short episode: rendering costs ~0.2-0.4 s a frame on lavapipe


def test_a_peg_insertion_video_shows_the_scene_and_the_force_it_felt(tmp_path):
    import imageio.v2 as imageio

    from platform.config import compose
    from platform.diagnostics.video import PANEL_WIDTH, EpisodeVideo
    from platform.tasks import make_env
    from platform.tasks.maniskill import RENDER_SIZE

    cfg = compose(["env=peg_insertion_side", f"env.max_episode_steps={STEPS}"])
    env = make_env(cfg.env, render=True)
    try:
        obs, _ = env.reset(seed=0)
        video = EpisodeVideo(STEPS)
        video.add(env, obs)
        rng = np.random.default_rng(0)
        for _ in range(STEPS):
            obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            video.add(env, obs)
    finally:
        env.close()
    frames = [f for f in imageio.get_reader(video.write(tmp_path / "episode.mp4"))]
    assert len(frames) == STEPS + 1
    assert frames[0].shape == (RENDER_SIZE, RENDER_SIZE + PANEL_WIDTH, 3)
    scene, panel = frames[-1][:, :RENDER_SIZE].astype(float), frames[-1][:, RENDER_SIZE:].astype(float)
    assert scene.std() > 20  # the table, the robot, the box: not a blank frame
    # The force line: blue pixels in the panel once the window holds samples (the panel is grey otherwise)
    blue = (panel[..., 2] > 150) & (panel[..., 0] < 120)
    assert blue.sum() > 20, "no force line drawn"
    assert len(video.forces) == STEPS + 1 and video.forces[0] == 0.0  # zeros before the first sample


@pytest.mark.integration
def test_checkpoints_become_artifacts_only_when_asked(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    for asked in ("false", "true"):
        result = run_platform("method=sac", "env=point_mass", "budget=smoke", "resume=never",
                              f"tracking.log_checkpoints={asked}",
                              f"tracking.uri={uri}", f"hydra.run.dir={tmp_path / asked}")
        assert result.returncode == 0, result.stderr[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("point_mass").experiment_id], JOB_RUNS)
    logged = {r.data.params["tracking.log_checkpoints"]: {a.path for a in client.list_artifacts(r.info.run_id)}
              for r in runs}
    assert logged["False"] == {"config.yaml", "overrides.txt"}
    assert logged["True"] == {"config.yaml", "overrides.txt", "checkpoint"}
    run = next(r for r in runs if r.data.params["tracking.log_checkpoints"] == "True")
    (checkpoint,) = client.list_artifacts(run.info.run_id, "checkpoint")
    assert checkpoint.path == "checkpoint/checkpoint.pt" and checkpoint.file_size > 10_000
