"""Temporal haptics on real ManiSkill3 physics: both wrench sources, the window, the interface."""
import gc
import weakref

import numpy as np
import pytest

from platform.bench.scenarios import (apply_force_at_tcp, contact_force, grasp_peg, haptic_env, link, peg_mass,
                                      place_wall_ahead, sine_motion, tcp_rotation)
from platform.config import compose
from platform.tasks import make_env, make_vector_env

# Each wrench source and observer method, as config overrides.
SOURCES = {"observer-momentum": ["env.haptics.source=observer", "env.haptics.observer_method=momentum"],
           "observer-direct": ["env.haptics.source=observer", "env.haptics.observer_method=direct"],
           "ft_sensor": ["env.haptics.source=ft_sensor"]}


@pytest.mark.parametrize("source", SOURCES)
def test_known_force_at_the_tcp_is_recovered_while_the_arm_moves(source):
    force = np.array([10.0, -5.0, -20.0])
    env = haptic_env(*SOURCES[source], "env.haptics.frame=base")
    env.reset(seed=0)
    apply_force_at_tcp(env, force)
    errors, torques, start = [], [], None
    for t in range(30):
        obs, *_ = env.step(sine_motion(t))
        start = start if start is not None else env.unwrapped.agent.tcp.pose.p.numpy().copy()
        if t >= 2:  # from the third step on the window holds only samples under the load
            errors.append(np.linalg.norm(obs["haptics"][:, :3] - force, axis=1).max())
            torques.append(np.abs(obs["haptics"][:, 3:]).max())
    travelled = np.linalg.norm(env.unwrapped.agent.tcp.pose.p.numpy() - start)
    assert travelled > 0.1, "the arm must actually move during the test"
    assert max(errors) < 1.5, f"max error {max(errors):.2f} N"
    assert max(torques) < 0.3  # a force through the TCP has no torque about it


@pytest.mark.parametrize("source", SOURCES)
def test_tcp_frame_is_the_base_frame_rotated(source):
    readings = {}
    for frame in ("base", "tcp"):
        env = haptic_env(*SOURCES[source], f"env.haptics.frame={frame}")
        env.reset(seed=0)
        apply_force_at_tcp(env, [3.0, 4.0, -12.0])
        for t in range(3):
            obs, *_ = env.step(sine_motion(t))
        readings[frame] = obs["haptics"][-1]
    rot = tcp_rotation(env)
    np.testing.assert_allclose(rot @ readings["tcp"][:3], readings["base"][:3], atol=1e-3)
    np.testing.assert_allclose(readings["base"][:3], [3.0, 4.0, -12.0], atol=1.5)


@pytest.mark.parametrize("source", SOURCES)
def test_a_grasped_peg_at_rest_reads_its_weight(source):
    env = haptic_env(*SOURCES[source], "env.haptics.frame=base")
    obs = grasp_peg(env, seed=0, hanging=True, settle_steps=20)
    weight = peg_mass(env) * 9.81
    reading = obs["haptics"][:, :3]
    assert reading.std(axis=0).max() < 0.02, "the peg must be at rest"
    assert np.linalg.norm(reading.mean(axis=0) - [0.0, 0.0, -weight]) < 0.3, (reading.mean(axis=0), weight)


@pytest.mark.parametrize("source", SOURCES)
def test_wall_contact_spike_appears_at_its_physics_step_against_the_motion(source):
    k, per_step = 10, 5
    env = haptic_env(*SOURCES[source], "env.haptics.frame=base", f"env.haptics.window={k}")
    grasp_peg(env, seed=0, settle_steps=3)
    axis = place_wall_ahead(env, gap=0.03)
    contacts = []
    base = env.unwrapped
    previous = base._after_simulation_step

    def record():
        previous()
        contacts.append(contact_force(env))

    base._after_simulation_step = record
    push = np.concatenate([0.2 * axis, [0, 0, 0, -1]]).astype(np.float32)
    for step in range(12):
        obs, *_ = env.step(push)
        touching = [i for i, f in enumerate(contacts[-per_step:]) if f > 1.0]
        if touching:
            break
    assert touching, "the peg never reached the wall"
    along = obs["haptics"][:, :3] @ axis  # negative: the wall pushes back against the motion
    index = k - per_step + touching[0]
    assert np.all(np.abs(along[:index]) < 2.0), along  # quiet before the contact
    assert along[index] < -5.0, along
    peak = obs["haptics"][int(np.argmin(along)), :3]
    # The spike points against the push; friction on the face adds a smaller tangential part.
    assert peak @ -axis > 0.8 * np.linalg.norm(peak)


@pytest.mark.parametrize("k", [1, 2, 4, 6, 10])
def test_window_shape_and_padding(k):
    # The unfiltered estimate: each sample under the load reads it in full (momentum lags by 1/K).
    env = haptic_env(f"env.haptics.window={k}", "env.haptics.frame=base", *SOURCES["observer-direct"])
    obs, _ = env.reset(seed=0)
    assert obs["haptics"].shape == (k, 6) and obs["haptics"].dtype == np.float32
    assert not obs["haptics"].any(), "zeros before the first physics sample"
    apply_force_at_tcp(env, [0.0, 0.0, -10.0])
    obs, *_ = env.step(np.zeros(7, dtype=np.float32))
    filled = min(k, 5)  # 100 Hz physics / 20 Hz control: five samples per step
    assert not obs["haptics"][: k - filled].any()
    assert np.all(obs["haptics"][k - filled:, 2] < -5.0)
    obs, _ = env.reset(seed=1)
    assert not obs["haptics"].any(), "the window starts empty in every episode"


def _rollout(env, seed, steps=6):
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for t in range(steps):
        obs, *_ = env.step(sine_motion(t))
        trace.append(obs)
    return trace


def test_same_seed_gives_identical_observations_with_noise():
    overrides = ["env.haptics.force_noise_std=0.5", "env.haptics.torque_noise_std=0.05", "env.haptics.lowpass_hz=30"]
    first, second = _rollout(haptic_env(*overrides), seed=7), _rollout(haptic_env(*overrides), seed=7)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a["state"], b["state"])
        np.testing.assert_array_equal(a["haptics"], b["haptics"])
    other = _rollout(haptic_env(*overrides), seed=8)
    assert not np.array_equal(first[-1]["haptics"], other[-1]["haptics"])


def test_bias_and_lowpass_are_applied():
    env = haptic_env("env.haptics.bias=[1,2,3,0,0,0]", "env.haptics.lowpass_hz=5", "env.haptics.frame=base",
                     *SOURCES["observer-direct"])  # unfiltered at the source: the stream's filter alone
    env.reset(seed=0)
    apply_force_at_tcp(env, [0.0, 0.0, -10.0])
    obs, *_ = env.step(np.zeros(7, dtype=np.float32))
    # The filter starts at the first sample (-10 N + bias), then stays there; bias shifts every axis.
    np.testing.assert_allclose(obs["haptics"][-1, :3], [1.0, 2.0, -7.0], atol=0.3)


def test_the_haptic_ablations_zero_the_window_or_remove_the_key():
    zeroed = make_env(compose(["ablation=haptic"]).env)
    obs, _ = zeroed.reset(seed=0)
    for _ in range(3):
        obs, *_ = zeroed.step(zeroed.action_space.sample())
    assert obs["haptics"].shape == (6, 6) and not obs["haptics"].any()  # the held peg weighs, and reads 0
    removed = make_env(compose(["ablation=haptic_removed"]).env)
    obs, _ = removed.reset(seed=0)
    assert set(obs) == {"state"} and set(removed.observation_space.spaces) == {"state"}


def test_vector_env_in_subprocesses_matches_single_envs():
    cfg = compose(["env.haptics.window=4"]).env
    vector = make_vector_env(cfg, num_envs=2)
    try:
        obs, _ = vector.reset(seed=[3, 4])
        assert obs["state"].shape == (2, 43) and obs["haptics"].shape == (2, 4, 6)
        actions = np.stack([sine_motion(0), sine_motion(5)])
        obs, *_ = vector.step(actions)
    finally:
        vector.close()
    for i, seed in enumerate([3, 4]):
        single = make_env(cfg)
        single.reset(seed=seed)
        expected, *_ = single.step(actions[i])
        np.testing.assert_allclose(obs["haptics"][i], expected["haptics"], atol=1e-5)
        np.testing.assert_allclose(obs["state"][i], expected["state"], atol=1e-5)


def test_reconfigured_scenes_are_still_collected_after_the_gc_freeze():
    env = haptic_env()
    env.reset(seed=0)
    old_scene = weakref.ref(env.unwrapped.scene)
    env.reset(seed=1)  # PegInsertionSide-v1 with one env rebuilds its scene on every reset
    gc.collect()
    assert old_scene() is None
    assert gc.get_freeze_count() > 0


def test_batched_path_matches_the_single_env_and_clears_windows_on_auto_reset():
    """The GPU code path (batched torch, ft_sensor), run here on a one-env CPU scene."""
    import torch

    from platform.tasks.maniskill import make_batched_env

    cfg = compose(["env.haptics.source=ft_sensor", "env.haptics.window=4"]).env
    batched, single = make_batched_env(cfg, num_envs=1), make_env(cfg)
    obs, _ = batched.reset(seed=5)
    single.reset(seed=5)
    assert obs["haptics"].shape == (1, 4, 6) and not obs["haptics"].any()
    for t in range(cfg.max_episode_steps):
        action = sine_motion(t)
        obs, _, terminated, truncated, _ = batched.step(torch.as_tensor(action)[None])
        expected, *_ = single.step(action)
        if t < 3:
            np.testing.assert_allclose(obs["haptics"][0].numpy(), expected["haptics"], atol=1e-4)
    assert bool(truncated[0]), "the episode ends at its time limit"
    assert not obs["haptics"].any(), "the auto-reset env starts with an empty window"


@pytest.mark.parametrize("gain", [50.0, 25.0])
def test_momentum_observer_is_a_first_order_filter_of_the_external_force(gain):
    """A constant force switched on at a physics step: r_n = F (1 - (1 - K dt)^n), n steps later."""
    env = haptic_env(*SOURCES["observer-momentum"], "env.haptics.frame=base", "env.haptics.window=10",
                     f"env.haptics.observer_gain={gain}")
    env.reset(seed=0)
    force = np.array([0.0, 8.0, -15.0])
    on = {"push": False}
    base = env.unwrapped
    previous = base._before_simulation_step

    def push():
        previous()
        if on["push"]:
            link(base, "panda_hand").add_force_at_point(force.astype(np.float32),
                                                       link(base, "panda_hand_tcp").entity_pose.p)

    base._before_simulation_step = push
    hold = np.zeros(7, dtype=np.float32)
    for _ in range(6):
        obs, *_ = env.step(hold)
    assert np.abs(obs["haptics"][:, :3]).max() < 0.1  # nothing touches the hand yet
    on["push"] = True
    for _ in range(2):  # 10 physics steps under the force
        obs, *_ = env.step(hold)
    decay = 1 - gain / env.unwrapped.sim_freq
    expected = force * (1 - decay ** np.arange(1, 11))[:, None]
    np.testing.assert_allclose(obs["haptics"][:, :3], expected, atol=0.15)


def test_free_motion_reads_the_held_pegs_weight_for_every_source_and_method():
    """The accuracy benchmark's free-motion scene: nothing touches, the arm carries the peg."""
    from platform.bench.haptics_accuracy import free_episode, free_metrics

    env = haptic_env("env.haptics.enabled=false")
    recorder = free_episode(env, seed=0)
    weight = peg_mass(env) * 9.81
    for name in recorder.sources:
        metrics = free_metrics(recorder, name, weight)
        assert len(metrics["low"]) > 20, name
        assert np.percentile(metrics["low"], 95) < 1.0, (name, np.percentile(metrics["low"], 95))
        assert metrics["spikes"] == 0 and metrics["all"].max() < 5.0, (name, metrics["all"].max())


@pytest.mark.parametrize("link_name, axis", [("panda_leftfinger", 1), ("panda_leftfinger", 2), ("panda_hand", 1)])
def test_a_known_load_on_a_finger_or_the_hand_is_read_in_full_by_every_source(link_name, axis):
    """With the fingers coupled by their drives (the peg tasks' default) every source reads 5 N on a
    finger along its own joint axis; with ManiSkill's PhysX tendon, which PhysX's reported joint
    forces leave out, the F/T sensor reads 1.2 N of it and the observer 5.8 N plus 2.7 N sideways."""
    from platform.bench.haptics_accuracy import known_load_episode

    env = haptic_env("env.haptics.enabled=false")
    recorder, truth = known_load_episode(env, link_name, axis)
    for name in recorder.sources:
        reading = recorder.series(name)[-1]
        np.testing.assert_allclose(reading[:3], truth[:3], atol=0.05, err_msg=name)
        np.testing.assert_allclose(reading[3:], truth[3:], atol=0.01, err_msg=name)


def test_finger_coupling_is_configurable_and_either_closes_both_fingers_together():
    tendon = make_env(compose(["env.haptics.enabled=false", "env.finger_coupling=tendon"]).env)
    drives = make_env(compose(["env.haptics.enabled=false"]).env)
    assert tendon.unwrapped.finger_coupling == "tendon" and drives.unwrapped.finger_coupling == "drives"
    # A closing grip moves both fingers together either way (the mimic controller's one target).
    for env in (tendon, drives):
        env.reset(seed=0)
        for _ in range(5):
            obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float32))
        qpos = obs["state"][:9]
        assert abs(qpos[7] - qpos[8]) < 1e-3 and qpos[7] < 0.03
