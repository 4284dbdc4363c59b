"""The MLflow UI as users see it: ``make server`` on a free port, a 2-job smoke multirun logging to
it, then headless Chromium (Playwright) on the runs page (the parent and both children, by name), a child's
run page (its description, metric charts) and its evaluation video, which the browser loads and
whose length it reports. The server is stopped at the end and its port closed.

``CGTHWM_UI_SCREENSHOTS=reports/ui`` also keeps the screenshots there (docs/tracking.md shows them)."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from tests.browser import chromium_page
from tests.helpers import mlflow_server, port_open, run_platform

pytestmark = pytest.mark.integration
EPISODE = 50  # PointMass-v0's episode: a video is its reset frame and one frame per step
RUN_NAME = "sac-point_mass-none-s{}"


def multirun(uri: str, tmp: Path):
    return run_platform("-m", "seed=0,1", "method=sac", "env=point_mass", "budget=smoke", "budget.video_every=1",
                        f"tracking.uri={uri}", f"hydra.sweep.dir={tmp / 'sweep'}")


@pytest.fixture(scope="module")
def served_multirun(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ui")
    with mlflow_server(tmp) as uri:
        result = multirun(uri, tmp)
        assert result.returncode == 0, result.stderr[-3000:]
        client = MlflowClient(uri)
        experiment = client.get_experiment_by_name("point_mass").experiment_id
        runs = client.search_runs([experiment])
        yield uri, client, experiment, runs, tmp
    assert not port_open(int(uri.rsplit(":", 1)[1])), "the server's port is still open"


def test_a_multirun_is_one_parent_run_with_each_job_a_child(served_multirun):
    _, client, experiment, runs, tmp = served_multirun
    # a classic ML experiment, which MLflow 3's UI opens on its runs (not its GenAI traces)
    assert client.get_experiment(experiment).tags["mlflow.experimentKind"] == "custom_model_development"
    parents = [r for r in runs if "multirun_key" in r.data.tags]
    assert len(parents) == 1 and len(runs) == 3
    parent = parents[0]
    assert parent.info.status == "FINISHED" and parent.info.run_name == "sac-point_mass multirun seed=0,1"
    assert parent.data.tags["hydra_sweep_dir"] == str(tmp / "sweep")
    assert "seed=0,1" in parent.data.tags["overrides"] and parent.data.tags["jobs"] == "2"
    children = sorted((r for r in runs if r is not parent), key=lambda r: r.info.run_name)
    assert [c.info.run_name for c in children] == [RUN_NAME.format(0), RUN_NAME.format(1)]
    for seed, child in enumerate(children):
        assert child.data.tags["mlflow.parentRunId"] == parent.info.run_id
        note = child.data.tags["mlflow.note.content"]
        assert note.startswith(f"sac on PointMass-v0, ablation none, budget smoke (300 steps), seed {seed}, commit ")
        assert f"(#/runs/{parent.info.run_id})" in note


def test_the_evaluation_video_is_an_mp4_of_one_episode(served_multirun):
    import imageio.v2 as imageio

    _, client, _, runs, tmp = served_multirun
    child = next(r for r in runs if r.info.run_name == RUN_NAME.format(0))
    videos = [a.path for a in client.list_artifacts(child.info.run_id, "videos")]
    assert videos == ["videos/eval_00000150.mp4", "videos/eval_00000300.mp4"]  # video_every=1: each evaluation
    path = client.download_artifacts(child.info.run_id, videos[-1], str(tmp))
    reader = imageio.get_reader(path)
    frames = [frame for frame in reader]
    assert len(frames) == EPISODE + 1 and frames[0].shape == (256, 256, 3)
    assert reader.get_meta_data()["codec"] == "h264" and reader.get_meta_data()["fps"] == 20
    from platform.tasks.point_mass import PointMass

    first = PointMass()
    first.reset(seed=1_000_000)  # evaluation episode 0 (env.eval_seed): what the video opens on
    off = np.abs(frames[0].astype(float) - first.render()).max(-1) > 40  # far beyond H.264's error
    assert off.mean() < 0.002  # another episode's first frame: 0.012 of the pixels
    assert 1_000 < Path(path).stat().st_size < 500_000
    assert child.data.metrics["perf/video_s"] > 0


def _browse(uri: str, experiment: str, parent: str, child: str, out: Path) -> dict:
    seen = {}
    with chromium_page(1920, 1000) as page:
        page.set_default_timeout(60_000)
        text = "document.body.innerText"
        page.goto(f"{uri}/#/experiments/{experiment}/runs")
        page.wait_for_function(f"{text}.includes('sac-point_mass multirun seed=0,1')")
        close = page.locator('[data-component-id="mlflow.assistant.chat_panel.close"]')
        if close.count():
            close.first.click()  # the assistant's panel would cover the table
        # A parent's children are folded under it: unfold them, as a user does with its "+"
        page.locator('button[data-component-id*="runnamecellrenderer"]').first.click()
        page.wait_for_function(f"{text}.includes('{RUN_NAME.format(0)}') && {text}.includes('{RUN_NAME.format(1)}')")
        seen["runs"] = page.inner_text("body")
        page.screenshot(path=out / "runs.png")

        page.goto(f"{uri}/#/experiments/{experiment}/runs/{child}")
        page.wait_for_function(f"{text}.includes('Description') && {text}.includes('eval/return')")
        seen["overview"] = page.inner_text("body")
        page.screenshot(path=out / "run_overview.png")

        page.goto(f"{uri}/#/experiments/{experiment}/runs/{child}/model-metrics")
        page.wait_for_function("document.querySelectorAll('.js-plotly-plot').length >= 4")
        seen["charts"] = page.inner_text("body")
        page.screenshot(path=out / "run_metrics.png")

        page.goto(f"{uri}/#/experiments/{experiment}/runs/{child}/artifacts/videos/eval_00000300.mp4")
        seen["video"] = page.wait_for_function("(v => v && v.readyState >= 1 && [v.duration, v.videoWidth, "
                                               "v.videoHeight])(document.querySelector('video'))").json_value()
        page.screenshot(path=out / "run_video.png")
    return seen


def test_the_ui_lists_the_parent_and_children_and_shows_a_childs_charts_and_video(served_multirun):
    uri, _, experiment, runs, tmp = served_multirun
    parent = next(r for r in runs if "multirun_key" in r.data.tags).info.run_id
    child = next(r for r in runs if r.info.run_name == RUN_NAME.format(0)).info.run_id
    seen = _browse(uri, experiment, parent, child, tmp)

    assert "3 matching runs" in seen["runs"]
    assert seen["runs"].index("multirun seed=0,1") < seen["runs"].index(RUN_NAME.format(1))  # the parent first
    assert "sac on PointMass-v0, ablation none, budget smoke (300 steps), seed 0" in seen["overview"]
    for chart in ("return", "success_once", "sac-point_mass-none-s0 (eval/return)"):
        assert chart in seen["charts"], chart
    duration, width, height = seen["video"]
    assert duration == pytest.approx((EPISODE + 1) / 20, abs=0.06) and (width, height) == (256, 256)
    keep = os.environ.get("CGTHWM_UI_SCREENSHOTS")
    if keep:
        for name in ("runs.png", "run_overview.png", "run_metrics.png", "run_video.png"):
            shutil.copy(tmp / name, Path(keep) / name)


def test_the_same_command_again_reopens_its_parent_and_skips_the_finished_jobs(served_multirun):
    uri, client, experiment, runs, tmp = served_multirun
    parent = next(r for r in runs if "multirun_key" in r.data.tags)
    result = multirun(uri, tmp)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "2 already finished (not launched)" in result.stderr
    again = client.search_runs([experiment])
    assert sorted(r.info.run_id for r in again) == sorted(r.info.run_id for r in runs)  # no new run
    assert client.get_run(parent.info.run_id).info.status == "FINISHED"
