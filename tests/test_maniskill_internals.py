"""The ManiSkill internals platform/tasks/maniskill_internals.py wraps: still there, with the signatures
and the behaviour it relies on. A failure here after a ManiSkill upgrade: re-check that module."""
import dataclasses
import inspect
import types

import gymnasium as gym
import mani_skill
import numpy as np
import pytest
import sapien
import torch
from mani_skill.agents.base_agent import BaseAgent
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.envs.scene import ManiSkillScene
from mani_skill.envs.tasks.tabletop.peg_insertion_side import PegInsertionSideEnv
from mani_skill.utils.building.articulation_builder import ArticulationBuilder
from mani_skill.utils.structs import Actor, Articulation, ArticulationJoint, Link

from platform.tasks import maniskill_internals as internals


def _parameters(function) -> list[tuple[str, object]]:
    return [(p.name, p.default) for p in inspect.signature(function).parameters.values()]


def _in_order(source: str, calls: list[str]) -> bool:
    positions = [source.find(call) for call in calls]
    return all(p >= 0 for p in positions) and positions == sorted(positions)


def test_the_installed_versions_are_those_the_wrapper_was_checked_against():
    assert mani_skill.__version__ == internals.CHECKED_AGAINST["mani_skill"]
    assert sapien.__version__.split("+")[0] == internals.CHECKED_AGAINST["sapien"]


def test_structs_keep_their_sapien_objects_in_objs():
    for struct in (Actor, Link, Articulation, ArticulationJoint):
        assert "_objs" in {f.name for f in dataclasses.fields(struct)}, struct
    with pytest.raises(ValueError):
        internals.physx_object(types.SimpleNamespace(_objs=[1, 2], name="two envs"))


def test_step_action_without_an_action_runs_the_physics_steps_between_the_hooks():
    assert _parameters(BaseEnv._step_action) == [("self", inspect.Parameter.empty), ("action", inspect.Parameter.empty)]
    for hook in ("_before_control_step", "_after_control_step", "_before_simulation_step", "_after_simulation_step"):
        assert _parameters(getattr(BaseEnv, hook)) == [("self", inspect.Parameter.empty)], hook
    source = inspect.getsource(BaseEnv._step_action)
    assert "if action is None:" in source
    assert _in_order(source, ["self._before_control_step()", "for _ in range(self._sim_steps_per_control):",
                              "self.agent.before_simulation_step()", "self._before_simulation_step()",
                              "self.scene.step()", "self._after_simulation_step()", "self._after_control_step()"])
    step = inspect.getsource(BaseEnv.step)
    assert _in_order(step, ["self._step_action(action)", "self._elapsed_steps += 1"])
    assert "return self._elapsed_steps" in inspect.getsource(BaseEnv.elapsed_steps.fget)


def test_the_remaining_private_names_exist_with_the_expected_signatures():
    assert _parameters(ManiSkillScene._gpu_fetch_all) == [("self", inspect.Parameter.empty)]
    assert internals.PEG_INSERTION_CLEARANCE == PegInsertionSideEnv._clearance == pytest.approx(0.003)
    assert "self._batched_episode_rng" in inspect.getsource(BaseEnv._set_episode_rng)
    # finger_coupling replaces ArticulationBuilder.build, which BaseAgent calls without arguments
    assert _parameters(ArticulationBuilder.build) == [("self", inspect.Parameter.empty), ("name", None),
                                                      ("fix_root_link", None), ("build_mimic_joints", True)]
    assert "builder.build()" in inspect.getsource(BaseAgent._load_articulation)


def test_finger_coupling_builds_without_mimic_joints_and_restores_the_builder(monkeypatch):
    calls = []

    def spy(self, name=None, fix_root_link=None, build_mimic_joints=True):
        calls.append((name, fix_root_link, build_mimic_joints))

    monkeypatch.setattr(ArticulationBuilder, "build", spy)
    with internals.finger_coupling("drives"):
        ArticulationBuilder.build(object(), "panda", True)
    with internals.finger_coupling("tendon"):
        ArticulationBuilder.build(object(), "panda", True)
    assert calls == [("panda", True, False), ("panda", True, True)]
    assert ArticulationBuilder.build is spy


@pytest.fixture(scope="module")
def env():
    import platform.tasks.peg_insertion  # noqa: F401  (registers PegInsertionSidePerturbed-v1)

    torch.set_num_threads(1)
    # PegInsertionSide-v1 as this project builds it: the same task with PhysicsStepHooks
    env = gym.make("PegInsertionSidePerturbed-v1", obs_mode="state", control_mode="pd_ee_target_delta_pose",
                   sim_backend="physx_cpu", render_backend="cpu")
    env.reset(seed=0)
    yield env.unwrapped
    env.close()


def test_physx_object_is_the_sapien_object_the_struct_reads(env):
    robot = internals.physx_object(env.agent.robot)
    assert isinstance(robot, sapien.physx.PhysxArticulation)
    np.testing.assert_array_equal(robot.get_qpos(), env.agent.robot.get_qpos()[0].numpy())
    tcp = internals.physx_object(env.agent.tcp)
    assert isinstance(tcp, sapien.physx.PhysxArticulationLinkComponent)
    np.testing.assert_array_equal(tcp.entity_pose.to_transformation_matrix(),
                                  env.agent.tcp.pose.sp.to_transformation_matrix())
    peg = internals.physx_object(env.peg)
    assert isinstance(peg, sapien.Entity) and peg.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
    np.testing.assert_array_equal(peg.pose.p, env.peg.pose.sp.p)
    joint = internals.physx_object(env.agent.robot.active_joints[0])
    assert isinstance(joint, sapien.physx.PhysxArticulationJoint)


def test_episode_rngs_are_seeded_by_reset(env):
    env.reset(seed=3)
    rngs = internals.episode_rngs(env)
    assert len(list(rngs)) == env.num_envs and isinstance(rngs[0], np.random.RandomState)
    first = rngs[0].uniform(size=4)
    env.reset(seed=3)
    np.testing.assert_array_equal(internals.episode_rngs(env)[0].uniform(size=4), first)


def test_physics_step_hooks_run_around_every_physics_step_in_order_and_can_be_removed(env):
    env.reset(seed=0)
    events = []
    qpos = lambda: env.agent.robot.get_qpos()[0].numpy().copy()  # noqa: E731
    remove = env.add_physics_step_hooks(before=lambda: events.append(("before", qpos())),
                                        after=lambda: events.append(("after", qpos())))
    remove_second = env.add_physics_step_hooks(after=lambda: events.append(("second", None)))
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    per_step = env.sim_freq // env.control_freq
    assert [e[0] for e in events] == ["before", "after", "second"] * per_step
    assert not np.array_equal(events[0][1], events[1][1]), "the scene steps between the hooks"
    remove()
    remove_second()
    events.clear()
    env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    assert events == []


def test_simulate_control_step_runs_the_physics_alone_and_count_control_step_counts_it(env):
    env.reset(seed=0)
    samples = []
    remove = env.add_physics_step_hooks(after=lambda: samples.append(1))
    steps = int(env.elapsed_steps[0])
    internals.simulate_control_step(env)
    assert len(samples) == env.sim_freq // env.control_freq
    assert int(env.elapsed_steps[0]) == steps
    internals.count_control_step(env)
    assert int(env.elapsed_steps[0]) == steps + 1
    remove()


def test_the_controller_target_is_set_through_its_state(env):
    """The insertion tier sets pd_ee_target_delta_pose's target (which the state observation carries)
    with the controller's public set_state."""
    env.reset(seed=0)
    arm = env.agent.controller.controllers["arm"]
    target = torch.tensor([[0.4, 0.1, 0.3, 0.0, 1.0, 0.0, 0.0]])
    arm.set_state({"target_pose": target})
    torch.testing.assert_close(arm.get_state()["target_pose"], target)
    assert torch.equal(env.agent.get_proprioception()["controller"]["arm"]["target_pose"], target)


def test_gpu_buffers_fetch_is_the_scenes(env):
    assert callable(getattr(env.scene, "_gpu_fetch_all"))
