"""Every ManiSkill internal this project relies on, wrapped here once.

Checked against ManiSkill 3.0.1 (``mani_skill.__version__``) with SAPIEN 3.0.3. ManiSkill offers no
public equivalent for any of these; where it has one, the code calls that instead (``Actor.pose``,
``Link.index`` / ``.joint`` / ``.mass`` / ``.cmass_local_pose`` / ``.disable_gravity``,
``Actor.set_pose`` / ``set_linear_velocity``, ``BaseEnv.obs_mode``, the controller's
``set_state``). tests/test_maniskill_internals.py asserts that each internal below still exists with
the signature and the behaviour used here, and fails when a ManiSkill upgrade changes one: re-check
this module then, and update CHECKED_AGAINST.

- ``physx_object``: a struct's SAPIEN object (the dataclass field ``_objs``). The one-env CPU code
  reads PhysX directly where ManiSkill's batched torch accessors lack the call (a pinocchio model
  with a chosen gravity, ``add_force_at_point``, per-joint drive targets, contacts) or where they
  would cost more per physics step than the step itself (the insertion tier's numpy step, the
  wrench observer at every physics step).
- ``episode_rngs``: ``BaseEnv._batched_episode_rng``, the per-env RNGs seeded by ``reset(seed=...)``
  that ManiSkill's own tasks draw their episodes from; no public accessor.
- ``simulate_control_step`` / ``count_control_step``: the physics of one control step without an
  action (``BaseEnv._step_action(None)``), and the step counter ``_elapsed_steps`` that
  ``BaseEnv.step`` advances; the public ``step`` would also compute ManiSkill's info, observation
  and reward, which the insertion tier replaces (see its ``step``).
- ``fetch_gpu_buffers``: ``ManiSkillScene._gpu_fetch_all``, which ManiSkill calls once per control
  step; the GPU haptics read link poses after every physics step.
- ``PEG_INSERTION_CLEARANCE``: ``PegInsertionSideEnv._clearance``, the hole's clearance.
- ``PhysicsStepHooks``: ManiSkill's per-physics-step hooks ``BaseEnv._before_simulation_step`` /
  ``_after_simulation_step`` (called around each ``scene.step()`` of a control step) have no public
  registration; this mixin overrides them once, in the tasks' classes, and runs the callbacks given
  to ``add_physics_step_hooks``.
- ``finger_coupling``: robots are built by ``ArticulationBuilder.build()`` deep inside
  ``BaseAgent._load_articulation``, with no way to pass ``build_mimic_joints``: the one remaining
  monkeypatch, of that method, for the time a robot is built.
"""
from __future__ import annotations

import contextlib
from typing import Callable

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.envs.tasks.tabletop.peg_insertion_side import PegInsertionSideEnv
from mani_skill.utils.building.articulation_builder import ArticulationBuilder

CHECKED_AGAINST = {"mani_skill": "3.0.1", "sapien": "3.0.3"}

PEG_INSERTION_CLEARANCE: float = PegInsertionSideEnv._clearance  # m between PegInsertionSide-v1's peg and hole walls


def physx_object(struct):
    """The SAPIEN object behind a ManiSkill struct of a one-env scene: the ``sapien.Entity`` of an
    Actor, the ``PhysxArticulationLinkComponent`` of a Link, the ``PhysxArticulation`` of an
    Articulation, the ``PhysxArticulationJoint`` of an ArticulationJoint."""
    objs = struct._objs
    if len(objs) != 1:
        raise ValueError(f"{struct.name!r} manages {len(objs)} SAPIEN objects; physx_object serves one-env scenes")
    return objs[0]


def episode_rngs(env: BaseEnv):
    """The per-env ``numpy.random.RandomState`` that ``reset(seed=...)`` seeds for the episode (a
    ManiSkill ``BatchedRNG``: item i, or the i-th in iteration, is env i's)."""
    return env._batched_episode_rng


def simulate_control_step(env: BaseEnv) -> None:
    """One control step of physics with no action sent to the controller (the joint targets are
    whatever was set): ManiSkill's ``_before_control_step``, then for every physics step the agent's
    ``before_simulation_step``, ``_before_simulation_step``, ``scene.step()``,
    ``_after_simulation_step``, then ``_after_control_step``."""
    BaseEnv._step_action(env, None)


def count_control_step(env: BaseEnv) -> None:
    """Advances ``env.elapsed_steps`` by one, as ``BaseEnv.step`` does."""
    env._elapsed_steps += 1


def fetch_gpu_buffers(scene) -> None:
    """Refreshes ManiSkill's GPU buffers (poses, velocities, qpos...) from PhysX, mid control step."""
    scene._gpu_fetch_all()


class PhysicsStepHooks:
    """Mixin for a ManiSkill task (before its ManiSkill base class): callbacks around every physics step.

    ``add_physics_step_hooks(before, after)`` registers either or both; they run after the task's own
    hooks, in the order they were added, and the function it returns removes them again.
    """

    def _physics_step_hooks(self) -> tuple[list, list]:
        hooks = self.__dict__.get("_physics_step_hook_lists")
        if hooks is None:
            hooks = self.__dict__["_physics_step_hook_lists"] = ([], [])
        return hooks

    def add_physics_step_hooks(self, before: Callable[[], None] | None = None,
                               after: Callable[[], None] | None = None) -> Callable[[], None]:
        befores, afters = self._physics_step_hooks()
        added = [(hooks, hook) for hooks, hook in ((befores, before), (afters, after)) if hook is not None]
        for hooks, hook in added:
            hooks.append(hook)

        def remove() -> None:
            for hooks, hook in added:
                if hook in hooks:
                    hooks.remove(hook)
        return remove

    def _before_simulation_step(self):
        super()._before_simulation_step()
        for hook in tuple(self._physics_step_hooks()[0]):
            hook()

    def _after_simulation_step(self):
        super()._after_simulation_step()
        for hook in tuple(self._physics_step_hooks()[1]):
            hook()


@contextlib.contextmanager
def finger_coupling(coupling: str):
    """Robots built inside it get their mimic joints as PhysX tendons (``tendon``) or not (``drives``)."""
    build = ArticulationBuilder.build
    if coupling == "drives":
        ArticulationBuilder.build = lambda self, name=None, fix_root_link=None, build_mimic_joints=True: build(
            self, name, fix_root_link, build_mimic_joints=False)
    try:
        yield
    finally:
        ArticulationBuilder.build = build
