# A laptop evening on CPU: long enough for learning curves to move on PegInsertionSide-v1.
name: laptop
total_steps: 100000
eval_every: 5000
eval_episodes: 10
method_overrides: {}
