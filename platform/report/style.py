"""How each of the paper's methods appears in every figure and table: its name, its colour
(fixed across all figures) and its class in Table I. CG-THWM is drawn last, on top.

This is the paper's roster: the methods an experiment may declare (a declared row without a
finished run is reported missing).
"""
from __future__ import annotations

from typing import NamedTuple

from agents import AGENTS


class Style(NamedTuple):
    label: str
    colour: str
    family: str  # Table I's "Class"


# Colours: Okabe and Ito's palette, told apart with the common colour-vision deficiencies
# (yellow is left out: it vanishes on white). Each row also has its own marker.
METHODS = {  # Table I's order
    "cgthwm": Style("CG-THWM (ours)", "#D55E00", "MBRL"),   # vermillion
    "tdmpc2": Style("TD-MPC2", "#0072B2", "MBRL"),          # blue
    "demo3": Style("DEMO³", "#CC79A7", "MBRL"),             # reddish purple
    "modem": Style("MoDem", "#E69F00", "MBRL"),             # orange
    "tdmpc": Style("TD-MPC", "#56B4E9", "MBRL"),            # sky blue
    "sac": Style("SAC", "#009E73", "MFRL"),                 # bluish green
    "ppo": Style("PPO", "#000000", "MFRL"),                 # black
}
assert set(METHODS) == set(AGENTS), "every method of agents/params.py needs a style here"
# Curves of one method (an ablation figure) take these, in the experiment's order.
# A method's ablations beside other methods keep its colour and take these, in the experiment's order.
LINESTYLES = ("-", "--", "-.", ":")
VARIANT_COLOURS = ("#D55E00", "#0072B2", "#009E73", "#E69F00", "#CC79A7", "#56B4E9", "#000000")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">")
