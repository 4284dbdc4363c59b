# ManiSkill3 PegInsertionSide-v1: Panda inserts a peg into a hole in a box lying on the table.
name: peg_insertion_side
id: PegInsertionSide-v1
obs_mode: state            # the paper's s_prop: ManiSkill's state vector (43 values)
control_mode: pd_ee_delta_pose   # PD end-effector pose increments (7-dim action)
reward_mode: dense         # ManiSkill's staged dense reward, shared by every method
max_episode_steps: 100
num_stages: 3              # info["stage"]: 0, 1 grasped, 2 aligned with the hole, 3 inserted (DEMO³'s stages)
sim_freq: 100              # physics steps per second; haptics are sampled at this rate
control_freq: 20           # actions per second (sim_freq/control_freq samples per action)
sim_backend: physx_cpu     # physx_cuda for GPU-batched simulation
render_backend: auto       # auto: gpu when CUDA is available, else cpu (Mesa lavapipe)
eval_seed: 1000000         # evaluation episode i resets with seed eval_seed + i, in every run
task_kwargs: {}           # extra keyword arguments for the ManiSkill env
finger_coupling: drives    # drives: the fingers share one drive target | tendon: ManiSkill's Panda, whose PhysX
                           # finger tendon every haptic source misreads (platform/tasks/peg_insertion.py)
annotations_in_obs: false # ComplexPeg-Hole only: the object's annotations as an observation key (the curriculum reads them from info)

haptics:                   # the paper's f_t: the last `window` wrench samples (platform/tasks/haptics.py)
  enabled: true            # false (ablation=haptic_removed) removes the `haptics` key from observations
  zeroed: false            # true (ablation=haptic): the window is there, all zeros (same network, no signal)
  source: observer         # observer: from joint torques and the robot model, as a Franka does | ft_sensor
  observer_method: direct  # direct: q'' from PhysX's exact finite difference, unfiltered | momentum: generalized-momentum
                           # observer, tau_ext low-passed at gain K (20 ms late on impacts; docs/environments.md "Haptics")
  observer_gain: 50.0      # K (1/s) of the momentum observer: time constant 1/K = 20 ms, 2 physics steps at 100 Hz
  frame: tcp               # tcp | base: axes the wrench is expressed in (torque about the TCP either way)
  window: 6                # k, samples stacked (newest last); zeros before an episode's first sample
  force_noise_std: 0.0     # N, white Gaussian noise added per sample
  torque_noise_std: 0.0    # N*m
  bias: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # constant offset [Fx, Fy, Fz, Tx, Ty, Tz]
  lowpass_hz: null         # first-order low-pass cutoff; null: unfiltered
