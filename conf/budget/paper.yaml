# The paper's budget (Table I): 5M interaction steps, needs GPUs.
name: paper
total_steps: 5000000
eval_every: 50000
eval_episodes: 20
method_overrides: {}
curriculum_overrides: {}
