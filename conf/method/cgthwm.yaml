# CG-THWM (the paper, Sec. IV-B), agents/cgthwm.py: TD-MPC2 with a temporal haptic encoder g over
# the wrench window and a gated fusion phi(h(s), g(f)) -> z. Everything else is TD-MPC2's.
defaults:
  - tdmpc2                 # the backbone's values, each commented there
  - _self_

name: cgthwm
haptic_dim: 128            # width of the per-frame embeddings, the attention and the haptic feature u
