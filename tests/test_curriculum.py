"""The contact-geometry curriculum's rules on synthetic success streams (no simulator), mixed
replay, and the reset options it hands to the env."""
import numpy as np
import pytest
import torch
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from agents.common.buffer import ReplayBuffer, StagedReplay, mixture_counts
from platform.curriculum import BUCKETS, Curriculum, HardCasePool, Task, reset_options
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import run_platform, sqlite_uri

EPISODE = 100  # env steps per episode in these streams


def config(**overrides):
    cfg = OmegaConf.load("conf/curriculum/contact_geometry.yaml")
    cfg.merge_with(dict(episodes_per_evaluation=5, window=4, m_of_k=3, thresholds=[0.7, 0.7], dwell_steps=5000,
                        smoothing_steps=2000) | overrides)
    return cfg


def feed(curriculum, successes, start_step=0, replay=False):
    """One training episode per value (success probability or outcome); returns the steps of promotions."""
    step, promoted = start_step, []
    for success in successes:
        step += EPISODE
        task = Task(curriculum.stage, step, replay, recurring=True)
        if "curriculum/promotion" in curriculum.record(task, bool(success), step):
            promoted.append(step)
    return step, promoted


def test_no_promotion_before_the_dwell_time_however_good_the_success():
    curriculum = Curriculum(config(dwell_steps=5000), seed=0)
    step, promoted = feed(curriculum, [1] * 49)           # 4,900 steps: the window is full and perfect
    assert promoted == [] and curriculum.stage == 0
    step, promoted = feed(curriculum, [1] * 5, step)       # the next evaluation after the dwell promotes
    assert promoted == [5000] and curriculum.stage == 1
    assert curriculum.promotions == [(5000, 2)]


def test_m_of_k_blocks_a_mean_carried_by_a_few_evaluations():
    # Evaluations 1.0, 1.0, 0.4, 0.6: mean 0.75 >= 0.7, but only 2 of 4 reach 0.7 (M = 3).
    curriculum = Curriculum(config(dwell_steps=0), seed=0)
    blocks = [[1] * 5, [1] * 5, [1, 1, 0, 0, 0], [1, 1, 1, 0, 0]]
    _, promoted = feed(curriculum, [s for block in blocks for s in block])
    assert np.mean(curriculum.evaluations) >= 0.7 and promoted == []
    # with M = 2 the same stream promotes
    curriculum = Curriculum(config(dwell_steps=0, m_of_k=2), seed=0)
    _, promoted = feed(curriculum, [s for block in blocks for s in block])
    assert promoted == [2000]


def test_a_noisy_stream_does_not_promote_on_lucky_evaluations_and_a_good_one_promotes_once_per_stage():
    # True success 0.45 against a threshold of 0.7: single evaluations of 10 episodes often read
    # 0.7 or more, which alone would promote; the window (K = 5, M = 4) never does.
    for seed in range(5):
        stream = np.random.default_rng(seed).random(1000) < 0.45
        windowed = Curriculum(config(dwell_steps=0, episodes_per_evaluation=10, window=5, m_of_k=4), seed=0)
        feed(windowed, stream)
        single = Curriculum(config(dwell_steps=0, episodes_per_evaluation=10, window=1, m_of_k=1), seed=0)
        _, promoted = feed(single, stream)
        assert windowed.stage == 0 and promoted, seed

    above = Curriculum(config(dwell_steps=1000), seed=0)
    _, promoted = feed(above, np.random.default_rng(0).random(600) < 0.9)
    assert above.stage == 2 and len(promoted) == 2        # through the stages, never back
    stages = [h["curriculum/stage"] for h in above.history]
    assert all(b >= a for a, b in zip(stages, stages[1:]))
    assert promoted[1] - promoted[0] >= 1000              # the dwell holds in stage 2 as well


def test_weights_interpolate_linearly_after_a_promotion():
    curriculum = Curriculum(config(dwell_steps=0, smoothing_steps=2000), seed=0)
    assert np.allclose(curriculum.weights(0), [1, 0, 0])
    _, promoted = feed(curriculum, [1] * 20)
    t0 = promoted[0]
    start, end = np.array([1.0, 0, 0]), np.array(config().stage_weights[1])
    np.testing.assert_allclose(curriculum.weights(t0), start)
    np.testing.assert_allclose(curriculum.weights(t0 + 1000), (start + end) / 2)
    np.testing.assert_allclose(curriculum.weights(t0 + 2000), end)
    np.testing.assert_allclose(curriculum.weights(t0 + 10_000), end)
    # bucket draws follow the weights: at the midpoint 0.65 easy, 0.35 medium, no hard
    buckets = np.array([curriculum.next_task(t0 + 1000).bucket for _ in range(4000)])
    assert abs(np.mean(buckets == 1) - 0.35) < 4 * np.sqrt(0.35 * 0.65 / 4000) and not (buckets == 2).any()


def test_a_promotion_mid_transition_starts_from_the_current_weights():
    curriculum = Curriculum(config(dwell_steps=0, smoothing_steps=10_000), seed=0)
    _, first = feed(curriculum, [1] * 20)
    step, second = feed(curriculum, [1] * 20, first[0])
    midway = curriculum.weights_from
    expected = np.array([1.0, 0, 0]) + (second[0] - first[0]) / 10_000 * (
        np.array(config().stage_weights[1]) - np.array([1.0, 0, 0]))
    np.testing.assert_allclose(midway, expected)
    np.testing.assert_allclose(curriculum.weights(second[0]), expected)  # no jump at the promotion


def test_hard_pool_entry_exit_and_resampling_rate():
    pool = HardCasePool(threshold=0.3, attempts=3, probability=0.1, capacity=10)
    rng = np.random.default_rng(0)
    pool.record((0, 7), True)
    assert pool.tracked == {}                              # a success is never tracked
    for _ in range(2):
        pool.record((0, 7), False)
    assert (0, 7) in pool.tracked and pool.size == 0       # failing, not yet over 3 attempts
    assert all(pool.draw(rng, stage=2) is None for _ in range(1000))  # tracked, not hard: never replayed
    pool.record((0, 7), False)
    assert pool.hard == [(0, 7)]                           # 0/3 < 0.3: in the pool
    pool.record((0, 7), True)
    assert (0, 7) not in pool.tracked and pool.size == 0   # 1/3 >= 0.3: it leaves
    # a configuration that keeps failing stays
    for _ in range(6):
        pool.record((1, 9), False)
    assert pool.size == 1
    # capacity: the oldest tracked configuration is forgotten
    for seed in range(20):
        pool.record((0, 100 + seed), False)
    assert len(pool.tracked) == 10 and (1, 9) not in pool.tracked
    for seed in range(10, 20):                             # make the tracked ones hard
        pool.record((0, 100 + seed), False)
        pool.record((0, 100 + seed), False)

    draws = [pool.draw(rng, stage=2) for _ in range(20_000)]
    rate = np.mean([d is not None for d in draws])
    assert abs(rate - 0.1) < 4 * np.sqrt(0.1 * 0.9 / 20_000)
    assert pool.draw(rng, stage=-1) is None                # no configuration of a bucket not yet reached


def test_a_synthetic_stream_replays_only_configurations_that_are_hard_when_drawn():
    # 8 configurations in bucket 0; the first two always fail, the third fails until its 6th try,
    # the rest always succeed. Replays must come only from configurations hard at that moment
    # (0 of their last 3 tries succeeded, threshold 0.3), and the third must leave once solved.
    curriculum = Curriculum(config(dwell_steps=10**9, configurations_per_bucket=8, recurring_share=1.0,
                                   pool={"probability": 0.3, "attempts": 3, "threshold": 0.3}), seed=0)
    seeds = [int(s) for s in curriculum.configurations[0]]
    tries = dict.fromkeys(seeds, 0)
    replays, entered = [], {}
    for episode in range(3000):
        hard_before = set(curriculum.pool.hard)
        task = curriculum.next_task(episode * EPISODE)
        assert task.bucket == 0 and task.seed in tries          # recurring_share=1: every draw from the fixed set
        if task.replay:
            assert (task.bucket, task.seed) in hard_before
            replays.append(task.seed)
        tries[task.seed] += 1
        rank = seeds.index(task.seed)
        success = rank >= 3 or (rank == 2 and tries[task.seed] >= 6)
        curriculum.record(task, success, episode * EPISODE)
        for key in curriculum.pool.hard:
            entered.setdefault(key[1], tries[key[1]])
    assert set(curriculum.pool.hard) == {(0, seeds[0]), (0, seeds[1])}
    assert entered[seeds[0]] == entered[seeds[1]] == 3            # hard exactly at the 3rd failure
    assert entered[seeds[2]] == 3 and (0, seeds[2]) not in curriculum.pool.tracked  # entered, then left
    assert set(replays) <= {seeds[0], seeds[1], seeds[2]}
    assert abs(np.mean([r in seeds[:2] for r in replays]) - 1) < 0.01 and len(replays) > 500


def test_ordinary_episodes_draw_fresh_configurations_and_only_the_recurring_share_can_become_hard():
    """The curriculum's episodes are as diverse as a run's without it: only ``recurring_share`` of them
    come from the fixed sets (so that the pool can measure a configuration over tries)."""
    curriculum = Curriculum(config(dwell_steps=10**9, configurations_per_bucket=8, recurring_share=0.2,
                                   pool={"probability": 0.0}), seed=0)
    fixed = {int(s) for s in curriculum.configurations[0]}
    tasks = [curriculum.next_task(i * EPISODE) for i in range(4000)]
    recurring = np.array([t.recurring for t in tasks])
    assert abs(recurring.mean() - 0.2) < 4 * np.sqrt(0.2 * 0.8 / 4000)
    assert all((t.seed in fixed) == t.recurring for t in tasks)      # fresh seeds are not the fixed ones
    assert len({t.seed for t in tasks if not t.recurring}) == (~recurring).sum()  # and never repeat
    for task in tasks[:300]:
        curriculum.record(task, False, 0)                             # everything fails
    assert {seed for _, seed in curriculum.pool.tracked} <= fixed     # a fresh failure is never tracked


def test_pool_replays_reach_next_task_and_do_not_count_for_promotion():
    curriculum = Curriculum(config(dwell_steps=0, pool={"probability": 1.0}), seed=0)
    for _ in range(3):
        curriculum.record(Task(0, 42, False, True), False, 100)
    task = curriculum.next_task(200)
    assert task == Task(0, 42, True, True)
    blocks_before = len(curriculum.evaluations), len(curriculum.block)
    curriculum.record(task, True, 300)
    assert (len(curriculum.evaluations), len(curriculum.block)) == blocks_before


def test_state_dict_round_trip_continues_identically():
    curriculum = Curriculum(config(dwell_steps=0), seed=3)
    rng = np.random.default_rng(1)
    feed(curriculum, rng.random(37) < 0.8)
    restored = Curriculum(config(dwell_steps=0), seed=99)
    restored.load_state_dict(curriculum.state_dict())
    assert [curriculum.next_task(5000) for _ in range(20)] == [restored.next_task(5000) for _ in range(20)]
    assert restored.stage == curriculum.stage and restored.history == curriculum.history


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="stage_weights"):
        Curriculum(config(stage_weights=[[1, 0, 0], [0.5, 0.6, 0], [0, 0, 1]]), seed=0)
    with pytest.raises(ValueError, match="thresholds needs 2"):
        Curriculum(config(thresholds=[0.7]), seed=0)
    with pytest.raises(ValueError, match="replay_mix"):
        Curriculum(config(replay_mix=[[1, 0, 0], [0.8, 0.2, 0]]), seed=0)
    with pytest.raises(ValueError, match="perturbation_intervals"):
        Curriculum(config(perturbation_intervals=[[0, 0.5], [0.5, 1.2], [0.2, 0.1]]), seed=0)
    with pytest.raises(ValueError, match="m_of_k"):
        Curriculum(config(m_of_k=6, window=5), seed=0)


@pytest.mark.parametrize("stage, expected", [(0, [1, 0, 0]), (1, [0.2, 0.8, 0]), (2, [0.1, 0.2, 0.7])])
def test_mixture_counts_follow_eq_6(stage, expected):
    mix = config().replay_mix
    rng = np.random.default_rng(0)
    counts = np.array([mixture_counts(rng, 256, stage, mix, [True] * 3) for _ in range(400)])
    assert (counts.sum(1) == 256).all()
    fractions = counts.sum(0) / counts.sum()
    n = counts.sum()
    for fraction, p in zip(fractions, expected):
        assert abs(fraction - p) <= 4 * np.sqrt(p * (1 - p) / n) + 1e-12, (fractions, expected)
    # our order is (stage 1, stage 2, stage 3) buffers; eq. 6's (current, prev, early) in stage 3 = (3, 2, 1)
    if stage == 2:
        assert fractions[2] > fractions[1] > fractions[0]


def test_staged_replay_keeps_stages_apart_and_mixes_them():
    template = ReplayBuffer(1000, {"state": (1,)}, 1, horizon=3, seed=0)
    staged = StagedReplay(template, config().replay_mix, seed=0)
    for stage in range(3):
        staged.stage = stage
        for t in range(50):  # observations tagged with their stage
            staged.add({"state": [stage]}, np.zeros(1), 0.0, {"state": [stage]}, done=t % 10 == 9)
    assert [b.size for b in staged.buffers] == [55, 55, 55]              # 5 episodes of 11 observations each
    staged.stage = 2
    states = torch.cat([staged.sample(256)["obs"]["state"][0, :, 0] for _ in range(50)])
    fractions = [(states == s).float().mean().item() for s in range(3)]
    np.testing.assert_allclose(fractions, [0.1, 0.2, 0.7], atol=0.02)
    # a stage whose buffer is still empty gives nothing; the others share its part
    fresh = StagedReplay(template, config().replay_mix, seed=0)
    for t in range(20):
        fresh.add({"state": [0]}, np.zeros(1), 0.0, {"state": [0]}, done=t == 19)
    fresh.stage = 1
    assert (fresh.sample(64)["obs"]["state"] == 0).all()


def test_reset_options_for_each_env():
    intervals = config().perturbation_intervals
    assert reset_options(Task(2, 5, False, False), "ComplexPegHole-v1", intervals) == {
        "perturbation": [0.667, 1.0], "tier": "hard"}
    assert reset_options(Task(0, 5, False, False), "PegInsertionSide-v1", intervals) == {"perturbation": [0.0, 0.333]}
    assert BUCKETS == ("easy", "medium", "hard")


@pytest.mark.parametrize("overrides, enabled", [
    ([], True),                                            # CG-THWM on PegInsertionSide-v1: perturbation axis
    (["env=complex_peg_hole"], True),
    (["ablation=curriculum"], False),
    (["method=tdmpc2"], False),                            # baselines: the full distribution ...
    (["method=sac", "curriculum.enabled=true"], True),     # ... unless asked
    (["env=point_mass_haptic"], False),                    # no axes to schedule
])
def test_who_gets_the_curriculum(overrides, enabled):
    from platform.config import compose
    from platform.curriculum import curriculum_enabled

    assert curriculum_enabled(compose(overrides)) is enabled


@pytest.mark.parametrize("name", ["tdmpc2", "tdmpc", "cgthwm", "sac"])
def test_every_replay_agent_trains_on_stage_mixed_batches(name):
    import gymnasium as gym

    from agents import make_agent

    small = {"tdmpc2": dict(model_size=1, num_samples=32, num_elites=4, num_pi_trajs=2, iterations=1),
             "cgthwm": dict(model_size=1, num_samples=32, num_elites=4, num_pi_trajs=2, iterations=1, haptic_dim=16),
             "tdmpc": dict(num_samples=32, num_elites=4, iterations=1),
             "sac": dict(learning_starts=10)}[name]
    from platform.config import compose

    params = OmegaConf.to_container(compose([f"method={name}"]).method, resolve=True) | small | (
        {} if name == "sac" else dict(seed_steps=10, batch_size=200))
    obs_space = gym.spaces.Dict({"state": gym.spaces.Box(-np.inf, np.inf, (5,), np.float32)})
    if name == "cgthwm":
        obs_space = gym.spaces.Dict(dict(obs_space.spaces, haptics=gym.spaces.Box(-np.inf, np.inf, (4, 6), np.float32)))
    agent = make_agent(name, obs_space, gym.spaces.Box(-1, 1, (2,), np.float32), params, seed=0)
    agent.stage_replay(config().replay_mix)
    rng = np.random.default_rng(0)
    for stage in range(2):
        agent.set_replay_stage(stage)
        for t in range(60):
            obs = {k: rng.standard_normal(s.shape).astype(np.float32) for k, s in obs_space.spaces.items()}
            agent.observe(obs, rng.uniform(-1, 1, 2).astype(np.float32), 0.0, obs, False, t % 20 == 19, {})
    buffer = agent.model.replay_buffer if name == "sac" else agent.buffer
    metrics = agent.update()
    assert metrics and all(np.isfinite(v) for v in metrics.values())
    counts = buffer.last_counts
    batch = 256 if name == "sac" else 200
    assert counts.sum() == batch and counts[0] > 0 and counts[1] > counts[0] and counts[2] == 0  # (0.2, 0.8, 0)


def _planar_offsets(env, seed=None, options=None) -> np.ndarray:
    """Peg and box (x, y, heading) away from the original's nominal pose, in its half-ranges
    (after a reset with `seed` and `options` when a seed is given)."""
    from platform.tasks.peg_insertion import BOX_RANGE, PEG_RANGE

    if seed is not None:
        env.reset(seed=seed, options=options)
    out = []
    for actor, ranges in ((env.unwrapped.peg, PEG_RANGE), (env.unwrapped.box, BOX_RANGE)):
        p, q = actor.pose.p[0].numpy(), actor.pose.q[0].numpy()
        xyyaw = np.array([p[0], p[1], 2 * np.arctan2(q[3], q[0])])
        out.append((xyyaw - np.array(ranges["centre"])) / np.array(ranges["half_range"]))
    return np.concatenate(out)


def test_reset_options_set_perturbation_interval_and_tier_in_the_simulator():
    from platform.config import compose
    from platform.tasks import make_env

    env = make_env(compose(["env=peg_insertion_side", "env.haptics.enabled=false"]).env)
    for low, high in config().perturbation_intervals:
        offsets = np.abs([_planar_offsets(env, seed, {"perturbation": [low, high]}) for seed in range(12)])
        assert offsets.min() >= low - 1e-4 and offsets.max() <= high + 1e-4, (low, high)
    original = np.abs([_planar_offsets(env, seed) for seed in range(12)])
    assert original.max() <= 1 + 1e-4 and original.min() < 0.333   # without the option: the original's ranges
    first = _planar_offsets(env, 5, {"perturbation": [0.3, 0.6]})
    np.testing.assert_allclose(_planar_offsets(env, 5, {"perturbation": [0.3, 0.6]}), first)  # a seed fixes it

    env = make_env(compose(["env=complex_peg_hole", "env.task_kwargs.dataset_size=300",
                            "env.haptics.enabled=false"]).env)
    for tier in BUCKETS:
        env.reset(seed=3, options={"tier": tier, "perturbation": [0.667, 1.0]})
        assert env.unwrapped.rows[0].tier == tier
        assert np.abs(_planar_offsets(env)[:3]).min() >= 0.667 - 1e-4   # the peg; the box is then tilted
    first = int(env.unwrapped.rows[0].object_id)
    env.reset(seed=3, options={"tier": "hard", "perturbation": [0.667, 1.0]})
    assert int(env.unwrapped.rows[0].object_id) == first


@pytest.mark.integration
def test_cgthwm_on_complex_peg_hole_promotes_through_every_stage_and_logs_it(tmp_path):
    """Zero thresholds stand in for high success (smoke episodes succeed by chance only): with the
    smoke budget's one-episode evaluations every episode ends a stage, until stage 3."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    result = run_platform("-m", "ablation=none,curriculum", "method=cgthwm", "env=complex_peg_hole",
                          "env.task_kwargs.dataset_size=3000", "budget=smoke", "curriculum.thresholds=[0,0]",
                          "curriculum.pool.probability=0", "hydra/launcher=parallel", f"tracking.uri={uri}",
                          f"hydra.sweep.dir={tmp_path / 'multirun'}", timeout=1500)
    assert result.returncode == 0, result.stderr[-3000:]
    client = MlflowClient(uri)
    runs = {r.data.tags["ablation"]: r for r in client.search_runs(
        [client.get_experiment_by_name("complex_peg_hole").experiment_id], JOB_RUNS)}
    assert set(runs) == {"none", "curriculum"} and all(r.info.status == "FINISHED" for r in runs.values())

    def history(run, key):
        return [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, key)]

    with_curriculum, without = runs["none"], runs["curriculum"]
    assert with_curriculum.data.tags["curriculum"] == "True" and without.data.tags["curriculum"] == "False"
    assert history(with_curriculum, "curriculum/promotion") == [(100, 2), (200, 3)]
    assert history(with_curriculum, "curriculum/stage") == [(100, 2), (200, 3), (300, 3)]
    assert history(with_curriculum, "curriculum/episode_bucket")[0] == (100, 1)     # stage 1: easy only
    assert history(with_curriculum, "curriculum/weight_easy")[0] == (100, 1.0)
    assert history(with_curriculum, "curriculum/weight_hard")[-1][1] > 0
    for name in ("hard_pool_size", "success_easy", "stage_success"):
        assert history(with_curriculum, f"curriculum/{name}")
    artifacts = {f.path for f in client.list_artifacts(with_curriculum.info.run_id, "diagnostics")}
    assert "diagnostics/curriculum_timeline.png" in artifacts
    assert not [k for k in without.data.metrics if k.startswith("curriculum/")]

    # Mixed replay: each stage's episode went to that stage's buffer; without it, one buffer.
    staged = torch.load(with_curriculum.data.tags["checkpoint"], weights_only=False)["state"]["buffer"]
    assert [b["size"] for b in staged["buffers"]] == [101, 101, 101]
    single = torch.load(without.data.tags["checkpoint"], weights_only=False)["state"]["buffer"]
    assert single["size"] == 303 and "buffers" not in single
