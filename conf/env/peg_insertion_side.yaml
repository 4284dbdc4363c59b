# ManiSkill3 PegInsertionSide-v1: Panda inserts a peg into a hole in a box lying on the table.
name: peg_insertion_side
id: PegInsertionSide-v1
obs_mode: state            # the paper's s_prop: ManiSkill's state vector (43 values)
control_mode: pd_ee_delta_pose   # PD end-effector pose increments (7-dim action)
reward_mode: dense         # ManiSkill's staged dense reward, shared by every method
max_episode_steps: 100
sim_backend: physx_cpu     # physx_cuda for GPU-batched simulation
render_backend: auto       # auto: gpu when CUDA is available, else cpu (Mesa lavapipe)
eval_seed: 1000000         # evaluation episode i resets with seed eval_seed + i, in every run
