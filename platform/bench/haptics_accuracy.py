"""``python -m platform.bench.haptics --accuracy``: how close each wrench source is to the truth, all
read at every physics step of the same scripted episodes on ComplexPegHole-v1.

Per object (fixed dataset rows, one reset seed each), two scenes (platform/bench/scenarios.py):
- push: the grasped peg is pushed along its axis against the block's face beside the hole. Truth:
  PhysX's peg-box contact force (normal impulses / dt). Reported: the ratio of the source's
  force along the normal (its pre-contact mean removed) to PhysX's, median over the contact
  samples; the onset delay in physics steps (first step over 2 N, PhysX vs source); and, per TCP
  axis, the RMS difference and correlation with the ideal F/T reading while in contact.
- free: the grasped peg is carried through a smooth motion that touches nothing. Truth: the
  held peg's weight. Reported: | |F| - m g | (mean, 95th percentile, max) at low acceleration
  (the peg's centre of mass under 1 m/s^2) and at all, spikes above 5 N, and the largest
  per-episode mean of |F| - m g (a bias).
- known loads: 5 N on the hand at the TCP and on the open left finger, along the finger's joint
  axis (TCP y) and across it (TCP z), the arm still. Truth: that force, and its torque about the TCP.

Everything runs once per ``env.finger_coupling`` (platform/tasks/peg_insertion.py): ``tendon``, the
Panda as ManiSkill ships it, whose finger tendon PhysX's reported joint forces leave out, and
``drives`` (the default), the same robot without it.
"""
from __future__ import annotations

import numpy as np

from platform.bench.scenarios import grasp_peg, haptic_env, link, peg_mass, place_wall_ahead, sine_motion
from platform.tasks.haptics import WrenchObserver, WristFTSensor
from platform.tasks.peg_insertion import FINGER_COUPLINGS
from platform.tiers import TIERS

SPIKE_N = 5.0
ONSET_N = 2.0
LOW_ACCELERATION = 1.0  # m/s^2
AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
KNOWN_LOADS = (("panda_hand", 1), ("panda_leftfinger", 1), ("panda_leftfinger", 2))  # (link, TCP axis)


def variants(base_env) -> dict:
    """The sources compared, built on one env's current scene (rebuilt after each reset)."""
    return {  # the first is the estimate before the momentum observer
        "direct, rigid gripper": WrenchObserver(base_env, "tcp", "direct", rigid_gripper=True),
        "direct": WrenchObserver(base_env, "tcp", "direct"),
        "momentum K=100": WrenchObserver(base_env, "tcp", "momentum", 100.0),
        "momentum K=50, rigid gripper": WrenchObserver(base_env, "tcp", "momentum", 50.0, rigid_gripper=True),
        "momentum K=50": WrenchObserver(base_env, "tcp", "momentum", 50.0),
        "momentum K=25": WrenchObserver(base_env, "tcp", "momentum", 25.0),
        "ft_sensor": WristFTSensor(base_env, "tcp"),
    }


class Recorder:
    """Reads every source, PhysX's peg-box contact force and the peg's state at each physics step."""

    def __init__(self, env):
        self.env, self.base = env, env.unwrapped
        self.sources, self.rows, self.recording = {}, [], False
        self.base.add_physics_step_hooks(before=self._before_step, after=self._after_step)

    def _before_step(self) -> None:
        if self.recording:
            for source in self.sources.values():
                source.before_step()

    def _after_step(self) -> None:
        if self.recording:
            self.rows.append(self._sample())

    def start(self) -> None:
        """From the next physics step on (sources built now, so each observer starts from rest here)."""
        self.sources, self.rows, self.recording = variants(self.base), [], True
        self.peg_velocity = self._peg_velocity()

    def stop(self) -> None:
        """Stops sampling: its hooks stay chained into the env (a later episode's reset may rebuild the
        scene its sources read) but do nothing more."""
        self.recording = False

    def _peg_velocity(self) -> np.ndarray:
        return self.base.peg.linear_velocity[0].numpy().copy()

    def _sample(self) -> dict:
        tcp = link(self.base, "panda_hand_tcp").entity_pose.to_transformation_matrix()[:3, :3]
        contact = self.base.scene.get_pairwise_contact_forces(self.base.peg, self.base.box).numpy()[0]
        velocity = self._peg_velocity()
        acceleration = (velocity - self.peg_velocity) / self.base.scene.px.timestep
        self.peg_velocity = velocity
        readings = {name: np.asarray(source.after_step(), dtype=np.float64).reshape(6)
                    for name, source in self.sources.items()}
        # The box pushes the peg; the peg passes that on to the hand: the force on the hand, TCP axes.
        return {"readings": readings, "contact": tcp.T @ contact, "acceleration": float(np.linalg.norm(acceleration)),
                "any_contact": bool(np.linalg.norm(contact) > 0)}

    def series(self, name: str) -> np.ndarray:
        return np.array([row["readings"][name] for row in self.rows])


def push_episode(env, seed: int):
    """Grasp, then push the peg head against the block face 3 cm ahead, 14 control steps."""
    recorder = Recorder(env)
    grasp_peg(env, seed=seed, settle_steps=3)
    axis = place_wall_ahead(env, gap=0.03)
    recorder.start()
    push = np.concatenate([0.2 * axis, [0, 0, 0, -1]]).astype(np.float32)
    for _ in range(14):
        env.step(push)
    recorder.stop()
    return recorder


def free_episode(env, seed: int):
    """Grasp, then 30 control steps of smooth motion away from everything."""
    import sapien

    recorder = Recorder(env)
    grasp_peg(env, seed=seed, settle_steps=3)
    env.unwrapped.box.set_pose(sapien.Pose([2.0, 2.0, 0.5]))  # out of reach: nothing to touch
    recorder.start()
    for t in range(30):
        env.step(sine_motion(t, scale=0.2))
    recorder.stop()
    return recorder


def known_load_episode(env, link_name: str, axis: int, newtons: float = 5.0):
    """A known force along TCP axis ``axis`` on ``link_name`` (the hand: at the TCP; the open left
    finger: at its origin, where 1 is its own joint axis and it rests on its limit), the arm holding
    still (after 5 control steps to settle), 6 control steps. Returns the recorder and the true wrench on the hand, TCP axes."""
    recorder = Recorder(env)
    env.reset(seed=0)
    still = np.array([0, 0, 0, 0, 0, 0, 1], dtype=np.float32)
    for _ in range(5):  # the arm settles from its randomized start first
        env.step(still)
    base = env.unwrapped
    force_tcp = np.eye(3)[axis] * newtons

    def point():
        target = "panda_hand_tcp" if link_name == "panda_hand" else link_name
        return link(base, target).entity_pose.p

    def load():
        rot = link(base, "panda_hand_tcp").entity_pose.to_transformation_matrix()[:3, :3]
        link(base, link_name).add_force_at_point((rot @ force_tcp).astype(np.float32), point())

    recorder.start()
    stop_loading = base.add_physics_step_hooks(before=load)
    for _ in range(6):
        env.step(still)
    recorder.stop()
    stop_loading()
    tcp = link(base, "panda_hand_tcp").entity_pose.to_transformation_matrix()
    lever = tcp[:3, :3].T @ (point() - tcp[:3, 3])
    return recorder, np.concatenate([force_tcp, np.cross(lever, force_tcp)])


def push_metrics(recorder, name: str) -> dict:
    contact = np.array([row["contact"] for row in recorder.rows])
    normal_truth = np.linalg.norm(contact, axis=1)
    touching = normal_truth > SPIKE_N
    if not touching.any():
        return {}
    first = int(np.argmax(normal_truth > ONSET_N))
    normal = contact[touching].mean(axis=0) / np.linalg.norm(contact[touching].mean(axis=0))
    force = recorder.series(name)[:, :3]
    baseline = force[:max(first, 1)].mean(axis=0)  # the held peg's weight before the contact
    along = (force - baseline) @ normal
    onset = int(np.argmax(along > ONSET_N)) if (along > ONSET_N).any() else len(along)
    ft = recorder.series("ft_sensor")
    diff = recorder.series(name)[touching] - ft[touching]
    corr = [np.corrcoef(recorder.series(name)[touching][:, i], ft[touching][:, i])[0, 1] for i in range(6)]
    return {"ratio": float(np.median(along[touching] / normal_truth[touching])), "onset": onset - first,
            "rms": np.sqrt((diff ** 2).mean(axis=0)), "corr": np.array(corr)}


def free_metrics(recorder, name: str, weight: float) -> dict:
    magnitude = np.linalg.norm(recorder.series(name)[:, :3], axis=1)
    deviation = np.abs(magnitude - weight)
    low = np.array([row["acceleration"] for row in recorder.rows]) < LOW_ACCELERATION
    quiet = ~np.array([row["any_contact"] for row in recorder.rows])
    return {"low": deviation[low], "all": deviation, "spikes": int((deviation[quiet] > SPIKE_N).sum()),
            "bias": float(np.mean(magnitude - weight))}


def main(per_tier: int = 2) -> None:
    for coupling in FINGER_COUPLINGS:
        table(per_tier, coupling)


def table(per_tier: int, coupling: str) -> None:
    push, free, names, objects = {}, {}, [], []
    for tier in TIERS:
        env = haptic_env("env=complex_peg_hole", f"env.task_kwargs.tier={tier}", "env.task_kwargs.dataset_size=300",
                         "env.haptics.enabled=false", f"env.finger_coupling={coupling}")
        for seed in range(per_tier):
            recorder = push_episode(env, seed)
            names = list(recorder.sources)
            objects.append(f"{tier} #{int(env.unwrapped.rows[0].object_id)}")
            for name in names:
                push.setdefault(name, []).append(push_metrics(recorder, name))
            recorder = free_episode(env, seed)
            weight = peg_mass(env) * 9.81
            for name in names:
                free.setdefault(name, []).append(free_metrics(recorder, name, weight))
        env.close()
    # PegInsertionSide-v1: the known loads need no object
    env = haptic_env("env.haptics.enabled=false", f"env.finger_coupling={coupling}")
    known = {(name, axis): known_load_episode(env, name, axis) for name, axis in KNOWN_LOADS}
    env.close()
    pushed = [i for i, m in enumerate(push[names[0]]) if m]
    print(f"\n## Finger coupling: {coupling}\n\nComplexPeg-Hole-v1 objects {', '.join(objects)} "
          f"(reset seeds 0..{per_tier - 1} per tier, dataset_size=300); every physics step at 100 Hz; "
          f"push contact reached on {len(pushed)} of {len(objects)}\n")
    print("| metric | " + " | ".join(names) + " |\n|" + "---|" * (len(names) + 1))

    def row(label, values):
        print(f"| {label} | " + " | ".join(values) + " |")

    contact = {n: [push[n][i] for i in pushed] for n in names}
    row("push: along normal / PhysX, median of objects", [f"{np.median([m['ratio'] for m in contact[n]]):.3f}"
                                                          for n in names])
    row("push: onset delay (physics steps), max", [f"{max(m['onset'] for m in contact[n])}" for n in names])
    for i, axis in enumerate(AXES):
        row(f"push: {axis} RMS vs F/T ({'N' if i < 3 else 'N m'})",
            [f"{np.mean([m['rms'][i] for m in contact[n]]):.2f}" for n in names])
    for i, axis in enumerate(AXES):
        row(f"push: {axis} correlation with F/T", [f"{np.mean([m['corr'][i] for m in contact[n]]):.2f}" for n in names])
    for scope in ("low", "all"):
        for stat, fn in (("mean", np.mean), ("p95", lambda v: np.percentile(v, 95)), ("max", np.max)):
            row(f"free, {scope} accelerations: abs(abs(F) - mg) {stat} (N)",
                [f"{fn(np.concatenate([m[scope] for m in free[n]])):.2f}" for n in names])
    row(f"free: samples > {SPIKE_N:g} N off the weight, no contact",
        [f"{sum(m['spikes'] for m in free[n])}" for n in names])
    row("free: largest per-episode bias (N)", [f"{max(abs(m['bias']) for m in free[n]):.2f}" for n in names])
    for (link_name, axis), (recorder, truth) in known.items():
        where = "the hand at the TCP" if link_name == "panda_hand" else "the open finger"
        row(f"known 5 N on {where} along TCP {'xyz'[axis]}: F{'xyz'[axis]} (N); max force / torque error (N; N m)",
            [f"{recorder.series(n)[-1, axis]:.2f}; {np.abs(recorder.series(n)[-1, :3] - truth[:3]).max():.2f} / "
             f"{np.abs(recorder.series(n)[-1, 3:] - truth[3:]).max():.2f}" for n in names])
