"""CG-THWM (agents/cgthwm.py): the temporal haptic encoder, the fusion, the haptic ablation."""
import gymnasium as gym
import numpy as np
import pytest
import torch
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from agents import make_agent
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import run_platform, sqlite_uri, start_platform

WINDOW = 6
STATE = gym.spaces.Box(-np.inf, np.inf, (43,), np.float32)
WITH_HAPTICS = gym.spaces.Dict({"haptics": gym.spaces.Box(-np.inf, np.inf, (WINDOW, 6), np.float32), "state": STATE})
STATE_ONLY = gym.spaces.Dict({"state": STATE})
ACTIONS = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)


def params(**overrides) -> dict:
    from platform.config import compose

    cfg = compose(["method=cgthwm"])
    return OmegaConf.to_container(cfg.method, resolve=False) | dict(
        episode_length=100, model_size=1, num_samples=32, num_elites=4, num_pi_trajs=2, iterations=2,
        batch_size=8, seed_steps=10) | overrides


def observation(rng, haptics=True) -> dict:
    obs = {"state": rng.standard_normal(43).astype(np.float32)}
    if haptics:
        obs["haptics"] = (20 * rng.standard_normal((WINDOW, 6))).astype(np.float32)
    return obs


def test_gradients_reach_the_haptic_encoder_and_the_fusion():
    agent = make_agent("cgthwm", WITH_HAPTICS, ACTIONS, params(), seed=0)
    rng = np.random.default_rng(0)
    obs = observation(rng)
    for t in range(40):
        next_obs = observation(rng)
        agent.observe(obs, rng.uniform(-1, 1, 7).astype(np.float32), float(rng.standard_normal()), next_obs,
                      False, t % 20 == 19, {})
        obs = next_obs
    agent.update()
    encoder = agent.model._encoder
    for name, module in (("g", encoder.haptic), ("gate", encoder.gate), ("fuse", encoder.fuse), ("h", encoder.state)):
        norms = [p.grad.norm() for p in module.parameters() if p.grad is not None]
        assert norms and sum(norms) > 0, name


def test_attention_is_a_distribution_over_frames():
    agent = make_agent("cgthwm", WITH_HAPTICS, ACTIONS, params(), seed=0)
    _, weights = agent.model._encoder.haptic(torch.randn(5, 3, WINDOW, 6) * 30)
    assert weights.shape == (5, 3, WINDOW)
    assert (weights >= 0).all()
    torch.testing.assert_close(weights.sum(-1), torch.ones(5, 3))
    attention = agent.attention(observation(np.random.default_rng(1)))
    assert attention.shape == (WINDOW,) and abs(attention.sum() - 1) < 1e-5


def test_one_frame_changes_the_latent_only_with_haptics():
    rng = np.random.default_rng(2)
    obs = observation(rng)
    changed = {"state": obs["state"], "haptics": obs["haptics"].copy()}
    changed["haptics"][2] += 50.0
    full = make_agent("cgthwm", WITH_HAPTICS, ACTIONS, params(), seed=0)
    ablated = make_agent("cgthwm", STATE_ONLY, ACTIONS, params(), seed=0)
    with torch.no_grad():
        assert not torch.allclose(full.encode_obs(obs), full.encode_obs(changed))
        torch.testing.assert_close(ablated.encode_obs(obs), ablated.encode_obs(changed))  # the key is ignored


def test_the_matched_haptic_ablation_keeps_the_network_and_only_zeroes_the_signal():
    """ablation=haptic (the default one) changes the input, not the capacity: the same parameters, a
    window of zeros; ablation=haptic_removed drops the key and with it g and the gate."""
    from platform.config import compose
    from platform.tasks import make_env

    def agent_for(ablation):
        env = make_env(compose(["env=point_mass_haptic", f"ablation={ablation}"]).env)
        obs, _ = env.reset(seed=0)
        for _ in range(3):
            obs, *_ = env.step(np.ones(2, dtype=np.float32))
        return make_agent("cgthwm", env.observation_space, env.action_space, params(), seed=0), obs

    (full, felt), (matched, zeroed), (removed, _) = (agent_for(a) for a in ("none", "haptic", "haptic_removed"))
    assert np.abs(felt["haptics"]).max() > 0 and not zeroed["haptics"].any()  # the same key, no signal
    assert matched.parameter_count == full.parameter_count
    assert matched.haptic_parameter_count == full.haptic_parameter_count > 0
    assert removed.parameter_count < full.parameter_count and removed.haptic_parameter_count == 0


def test_observed_annotations_do_not_shift_the_haptic_window():
    """ComplexPeg-Hole's annotations sort before the haptics: the encoder must find the window by key
    (env.annotations_in_obs=true once fed the haptic encoder the annotations)."""
    spaces = gym.spaces.Dict({"annotations": gym.spaces.Box(-np.inf, np.inf, (27,), np.float32),
                              "haptics": WITH_HAPTICS["haptics"], "state": STATE})
    agent = make_agent("cgthwm", spaces, ACTIONS, params(), seed=0)
    rng = np.random.default_rng(3)
    obs = observation(rng) | {"annotations": rng.standard_normal(27).astype(np.float32)}
    encoder = agent.model._encoder
    with torch.no_grad():
        agent.encode_obs(obs)
        from_window = encoder.haptic(torch.as_tensor(obs["haptics"])[None])[1]
        torch.testing.assert_close(encoder.last_attention, from_window)  # g saw the haptics, not annotations
        other = obs | {"annotations": obs["annotations"] + 5.0}
        assert not torch.allclose(agent.encode_obs(obs), agent.encode_obs(other))  # h sees the annotations
        agent.encode_obs(other)
        torch.testing.assert_close(encoder.last_attention, from_window)


def test_the_haptic_ablation_is_tdmpc2_on_the_state():
    full = make_agent("cgthwm", WITH_HAPTICS, ACTIONS, params(), seed=0)
    ablated = make_agent("cgthwm", STATE_ONLY, ACTIONS, params(), seed=0)
    tdmpc2 = make_agent("tdmpc2", STATE_ONLY, ACTIONS, params(name="tdmpc2"), seed=0)
    assert ablated.haptic_parameter_count == 0 and ablated.attention(observation(np.random.default_rng(0))) is None
    assert ablated.parameter_count == tdmpc2.parameter_count
    assert full.haptic_parameter_count > 0 and full.parameter_count > ablated.parameter_count


@pytest.mark.integration
def test_haptics_decide_the_toy_task(tmp_path):
    """PointMassHaptic-v0 hides the goal from the state; only the force window shows it."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    jobs = {ablation: start_platform("method=cgthwm", "env=point_mass_haptic", "budget=toy", f"ablation={ablation}",
                                     "budget.total_steps=4000", "budget.eval_every=4000",
                                     "seed=0", "torch_threads=1", f"tracking.uri={uri}",
                                     f"hydra.run.dir={tmp_path / ablation}", log=tmp_path / f"{ablation}.log")
            for ablation in ("none", "haptic")}  # one core each
    for ablation, job in jobs.items():
        assert job.wait(timeout=1200) == 0, (tmp_path / f"{ablation}.log").read_text()[-3000:]
    client = MlflowClient(uri)
    runs = {r.data.tags["ablation"]: r for r in client.search_runs(
        [client.get_experiment_by_name("point_mass_haptic").experiment_id], JOB_RUNS)}
    final = {a: client.get_metric_history(r.info.run_id, "eval/return")[-1].value for a, r in runs.items()}
    assert final["none"] > 3 * final["haptic"] + 3, final
    assert runs["none"].data.tags["parameters"] == runs["haptic"].data.tags["parameters"]  # matched: one network
    artifacts = [f.path for f in client.list_artifacts(runs["none"].info.run_id, "diagnostics")]
    assert artifacts == ["diagnostics/haptic_attention.png"]
    assert not client.list_artifacts(runs["haptic"].info.run_id, "diagnostics")  # no attention over zeros


@pytest.mark.integration
def test_ablation_multirun_logs_every_job(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    # The sweep's mechanics, not the simulator: the haptic toy (no ManiSkill step, 50-step episodes)
    result = run_platform("-m", "ablation=haptic,window", "seed=0", "budget=smoke", "env=point_mass_haptic",
                          f"tracking.uri={uri}",
                          "hydra/launcher=parallel",  # two at a time: half the CI time of one after another
                          f"hydra.sweep.dir={tmp_path / 'multirun'}", timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("point_mass_haptic").experiment_id], JOB_RUNS)
    assert all(r.info.status == "FINISHED" and r.data.tags["method"] == "cgthwm" for r in runs)
    assert sorted(r.data.tags["ablation"] for r in runs) == sorted(
        ["haptic", "window_1", "window_2", "window_4", "window_6", "window_10"])
    for run in runs:
        window = run.data.params["env.haptics.window"]
        # The values the agent used, not the config's nulls: size 1's ensemble, the heuristic discount.
        assert (run.data.params["method.num_q"], run.data.params["method.discount"]) == ("2", "0.95")
        assert run.data.params["method.mlp_dim"] == "128"  # the smoke budget's width
        assert run.data.params["env.haptics.zeroed"] == ("True" if run.data.tags["ablation"] == "haptic" else "False")
        if run.data.tags["ablation"] != "haptic":
            assert run.data.tags["ablation"] == f"window_{window}"
        assert [m.step for m in client.get_metric_history(run.info.run_id, "eval/success_once")] == [150, 300]
        assert client.get_metric_history(run.info.run_id, "update/value_loss")
