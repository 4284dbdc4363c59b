"""Temporal haptics: a 6-axis end-effector wrench sampled at the physics rate, and its k-frame window.

Every sample is the wrench the environment exerts on the end effector (the hand, its fingers
and whatever they hold), as [Fx, Fy, Fz, Tx, Ty, Tz] in N and N*m, the torque taken about the
TCP, expressed in the TCP frame (``frame: tcp``) or the robot base frame (``frame: base``).

Sources:
- ``observer`` (default), as a real Franka estimates it: external joint torques are the model's
  inverse dynamics M(q)q'' + C(q,q')q' + g(q) (the robot's pinocchio model) minus the measured
  joint torques, mapped to the TCP through the Jacobian: tau_ext = J^T F. The joint torque
  sensors are the joint-axis components of PhysX's incoming joint forces, q'' the finite
  difference of q' over the physics step (exact for PhysX's integrator; ``observer_method:
  direct``, the default) or, as torque-controlled arms do, none: a generalized-momentum observer
  (``momentum``). CPU simulation only.
- ``ft_sensor``: an ideal wrist F/T sensor, the hand link's incoming joint force (from link 8),
  with the weight and linear inertia of the hand subtree compensated as a calibrated sensor
  would (rotational inertia of the hand, < 0.05 N*m at the motions used here, is neglected).
  Written batched in torch, so the same code serves CPU and GPU simulation.

Both read PhysX's reported joint forces, which leave out the force of a PhysX tendon: on a Panda
whose fingers are coupled by one (ManiSkill's, ``env.finger_coupling: tendon``) loads along the
fingers' axis are misread; the peg tasks default to ``drives`` (platform/tasks/peg_insertion.py).
"""
from __future__ import annotations

import numpy as np
import torch

from platform.tasks.maniskill_internals import PhysicsStepHooks, fetch_gpu_buffers, physx_object

HAND_SUBTREE = ("panda_hand", "panda_hand_tcp", "panda_leftfinger", "panda_rightfinger",
                "camera_base_link", "camera_link")


def _short(name: str) -> str:
    """ManiSkill link names carry scene and robot prefixes: 'scene-0-panda_wristcam_panda_hand'."""
    for candidate in HAND_SUBTREE:
        if name.endswith("_" + candidate) or name == candidate:
            return candidate
    return name


def _robot_gravity(base_env) -> np.ndarray:
    """ManiSkill disables gravity on robot links (it balances passive forces that way)."""
    links = base_env.agent.robot.get_links()
    if all(bool(link.disable_gravity.all()) for link in links):
        return np.zeros(3)
    return np.asarray(base_env.scene.px.get_config().gravity, dtype=np.float64)


class WrenchObserver:
    """External wrench from joint torques and the rigid-body model, one CPU env.

    ``method``: ``direct`` (the config's default): tau_ext = M q'' + C q' + g - tau with q'' the
    finite difference of q' over the physics step, unfiltered. ``momentum``: the generalized-momentum
    observer of torque-controlled arms: r = K (p - p0 - integral of (tau + C^T q' - g + r) dt) with
    p = M(q) q', so that r' = K (tau_ext - r), a first-order low-pass of the true external joint
    torque with time constant 1/K (``gain`` K, 1/s); it needs no joint acceleration.
    The fingers' joints move in PhysX (the contact solver drives them while they squeeze), so
    their rates enter the model; ``rigid_gripper`` zeroes them instead, as Franka's model of a
    rigid load does (the earlier estimate; kept for the accuracy benchmark).
    """

    def __init__(self, base_env, frame: str, method: str = "direct", gain: float = 50.0,
                 rigid_gripper: bool = False):
        if base_env.gpu_sim_enabled:
            raise ValueError("haptics.source=observer needs the CPU pinocchio model; "
                             "with sim_backend=physx_cuda use haptics.source=ft_sensor")
        self.frame, self.method, self.gain, self.rigid_gripper = frame, method, gain, rigid_gripper
        # PhysX's own articulation: a pinocchio model with the links' gravity (ManiSkill's takes none) and
        # numpy reads at every physics step, cheaper than the batched torch accessors
        self.px = physx_object(base_env.agent.robot)
        self.model = self.px.create_pinocchio_model(gravity=_robot_gravity(base_env).tolist())
        self.tcp = next(link for link in self.px.links if _short(link.name) == "panda_hand_tcp")
        self.child_links = [joint.child_link.index for joint in self.px.active_joints]
        self.n_arm = sum(joint.type.startswith("revolute") for joint in self.px.active_joints)
        self.dt = base_env.scene.px.timestep
        self.momentum0 = None  # p0, set at the first physics step after the reset
        self.integral = self.residual = np.zeros(len(self.child_links))

    def before_step(self) -> None:
        self.q, self.v = self.px.get_qpos().copy(), self.px.get_qvel().copy()
        if self.rigid_gripper:
            self.v[self.n_arm:] = 0.0

    def _measured_torques(self) -> np.ndarray:
        """Joint torque sensors: the axis (x of the joint frame) component of the incoming torque."""
        return self.px.get_link_incoming_joint_forces()[self.child_links, 3]

    def _external_torques(self) -> np.ndarray:
        v_next = self.px.get_qvel().copy()
        if self.rigid_gripper:
            v_next[self.n_arm:] = 0.0
        tau = self._measured_torques()
        if self.method == "direct":
            return self.model.compute_inverse_dynamics(self.q, self.v, (v_next - self.v) / self.dt) - tau
        if self.momentum0 is None:
            self.momentum0 = self.model.compute_generalized_mass_matrix(self.q) @ self.v
        momentum = self.model.compute_generalized_mass_matrix(self.px.get_qpos()) @ v_next  # p = M(q) q'
        coriolis = self.model.compute_coriolis_matrix(self.q, self.v)
        gravity = self.model.compute_inverse_dynamics(self.q, np.zeros_like(self.v), np.zeros_like(self.v))
        self.integral = self.integral + (tau + coriolis.T @ self.v - gravity + self.residual) * self.dt
        self.residual = self.gain * (momentum - self.momentum0 - self.integral)
        return self.residual

    def after_step(self) -> np.ndarray:
        tau_ext = self._external_torques()[: self.n_arm]
        jac = self.model.compute_single_link_local_jacobian(self.q, self.tcp.index)[:, : self.n_arm]
        wrench = np.linalg.solve(jac @ jac.T, jac @ tau_ext)  # least squares of tau_ext = J^T F
        if self.frame == "base":
            rot = self.tcp.entity_pose.to_transformation_matrix()[:3, :3]
            wrench = np.concatenate([rot @ wrench[:3], rot @ wrench[3:]])
        return wrench


def subtree_external_wrench(incoming: torch.Tensor, joint_rot: torch.Tensor, joint_pos: torch.Tensor,
                            masses: torch.Tensor, com_acc: torch.Tensor, com_pos: torch.Tensor,
                            tcp_pos: torch.Tensor, gravity: torch.Tensor) -> torch.Tensor:
    """Newton-Euler on the hand subtree: what the environment applies, about the TCP, world axes.

    incoming (N,6): force and torque from link 8 on the hand, in the hand joint's frame, whose
    rotation and origin are joint_rot (N,3,3) and joint_pos (N,3). masses (L,), com_acc and
    com_pos (N,L,3) are the subtree links'. Returns (N,6).
    """
    force_in = torch.einsum("nij,nj->ni", joint_rot, incoming[:, :3])
    torque_in = torch.einsum("nij,nj->ni", joint_rot, incoming[:, 3:])
    inertial = masses[None, :, None] * (com_acc - gravity)  # m (a - g) of every link
    force_ext = inertial.sum(1) - force_in
    torque_ext = (torch.linalg.cross(com_pos - tcp_pos[:, None], inertial).sum(1)
                  - torque_in - torch.linalg.cross(joint_pos - tcp_pos, force_in))
    return torch.cat([force_ext, torque_ext], dim=1)


class WristFTSensor:
    """Ideal wrist F/T sensor on the hand, batched over N envs; CPU (N = 1) or GPU simulation.

    Reads everything through ManiSkill's batched structs, so this one code path is what runs
    (and is tested) on the CPU and what runs on physx_cuda.
    """

    def __init__(self, base_env, frame: str):
        self.frame, self.env = frame, base_env
        robot = base_env.agent.robot
        self.robot = robot
        self.links = [next(l for l in robot.get_links() if _short(l.name) == name) for name in HAND_SUBTREE]
        self.hand, self.tcp = self.links[0], self.links[1]
        self.hand_index = int(self.hand.index[0])  # the same in every env
        self.joint_in_hand = self.hand.joint.pose_in_child  # the joint from link 8 into the hand
        self.com_local = [link.cmass_local_pose for link in self.links]
        self.masses = torch.tensor([float(link.mass[0]) for link in self.links], dtype=torch.float32,
                                   device=base_env.device)
        self.gravity = torch.as_tensor(_robot_gravity(base_env), dtype=torch.float32, device=base_env.device)
        self.dt = base_env.scene.px.timestep

    def _com_velocities(self) -> torch.Tensor:
        return torch.stack([link.linear_velocity for link in self.links], dim=1)

    def before_step(self) -> None:
        self.v0 = self._com_velocities()

    def after_step(self) -> torch.Tensor:
        if self.env.gpu_sim_enabled:  # ManiSkill fetches GPU buffers once per control step only
            fetch_gpu_buffers(self.env.scene)
        joint = (self.hand.pose * self.joint_in_hand).to_transformation_matrix()
        tcp = self.tcp.pose.to_transformation_matrix()
        com_pos = torch.stack([(link.pose * com).p for link, com in zip(self.links, self.com_local)], dim=1)
        wrench = subtree_external_wrench(
            self.robot.get_link_incoming_joint_forces()[:, self.hand_index].to(joint),
            joint[:, :3, :3], joint[:, :3, 3], self.masses, (self._com_velocities() - self.v0) / self.dt,
            com_pos, tcp[:, :3, 3], self.gravity)
        if self.frame == "tcp":  # world axes -> TCP axes: R^T x
            rot = tcp[:, :3, :3]
            wrench = torch.cat([torch.einsum("nji,nj->ni", rot, wrench[:, :3]),
                                torch.einsum("nji,nj->ni", rot, wrench[:, 3:])], dim=1)
        return wrench


SOURCES = {"observer": WrenchObserver, "ft_sensor": WristFTSensor}
OBSERVER_METHODS = ("momentum", "direct")


def make_source(base_env, cfg):
    """The configured wrench source (platform/schema.py checked its values)."""
    if cfg.source == "observer":
        return WrenchObserver(base_env, cfg.frame, cfg.observer_method, cfg.observer_gain)
    return WristFTSensor(base_env, cfg.frame)


class HapticStream:
    """Samples a source at every physics step into a (N, k, 6) window, with bias, noise and a low-pass.

    Hooks into the task's per-physics-step callbacks (``PhysicsStepHooks``, which this project's
    ManiSkill tasks have), so with sim_freq/control_freq = 100/20 each control step adds 5 samples.
    The window holds the newest sample last; at an episode start it is zeros (no reading exists
    before the first physics step), then fills from the right.
    """

    def __init__(self, base_env, cfg):
        # source, frame and window are validated by platform/schema.py before any job starts
        self.env, self.cfg = base_env, cfg
        device = base_env.device
        self.noise_std = torch.tensor([cfg.force_noise_std] * 3 + [cfg.torque_noise_std] * 3, device=device)
        self.bias = torch.tensor(list(cfg.bias), dtype=torch.float32, device=device)
        dt = 1.0 / base_env.sim_freq
        self.alpha = 1.0 - np.exp(-2 * np.pi * cfg.lowpass_hz * dt) if cfg.lowpass_hz else 1.0
        self.biased, self.noisy = any(cfg.bias), bool(cfg.force_noise_std or cfg.torque_noise_std)  # per-step checks
        self.generator = torch.Generator(device=device)
        self.window = torch.zeros(base_env.num_envs, cfg.window, 6, device=device)
        self.filtered = torch.zeros(base_env.num_envs, 6, device=device)
        self.fresh = torch.ones(base_env.num_envs, dtype=torch.bool, device=device)
        self.source = None
        if not isinstance(base_env, PhysicsStepHooks):
            raise TypeError(f"haptics sample at every physics step through PhysicsStepHooks, which "
                            f"{type(base_env).__name__} lacks: use one of this project's tasks")
        base_env.add_physics_step_hooks(before=self._before_step, after=self._after_step)

    def _before_step(self) -> None:
        if self.source is not None:
            self.source.before_step()

    def _after_step(self) -> None:
        if self.source is not None:
            self._push(self.source.after_step())

    def reset(self, seed: int | None, env_mask: torch.Tensor | None = None) -> None:
        """After the env's reset: rebind to the (possibly rebuilt) scene and clear the window."""
        # handles go stale on reconfigure; the matched haptic ablation (zeroed) samples nothing
        self.source = None if self.cfg.zeroed else make_source(self.env, self.cfg)
        if seed is not None:
            self.generator.manual_seed(int(seed))
        mask = slice(None) if env_mask is None else env_mask
        self.window[mask] = 0.0
        self.fresh[mask] = True

    def _push(self, wrench) -> None:
        wrench = torch.as_tensor(wrench, dtype=torch.float32, device=self.window.device).reshape(-1, 6)
        if self.biased:
            wrench = wrench + self.bias
        if self.noisy:
            noise = torch.randn(wrench.shape, generator=self.generator, device=wrench.device)
            wrench = wrench + noise * self.noise_std
        if self.alpha < 1.0:  # first-order low-pass; a fresh episode starts the filter at its first sample
            wrench = torch.where(self.fresh[:, None], wrench, self.filtered + self.alpha * (wrench - self.filtered))
            self.fresh[:] = False
        self.filtered = wrench
        self.window = torch.roll(self.window, shifts=-1, dims=1)
        self.window[:, -1] = wrench
