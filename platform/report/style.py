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


METHODS = {  # Table I's order
    "cgthwm": Style("CG-THWM (ours)", "#d62728", "MBRL"),
    "tdmpc2": Style("TD-MPC2", "#1f77b4", "MBRL"),
    "demo3": Style("DEMO³", "#9467bd", "MBRL"),
    "modem": Style("MoDem", "#8c564b", "MBRL"),
    "tdmpc": Style("TD-MPC", "#17becf", "MBRL"),
    "sac": Style("SAC", "#2ca02c", "MFRL"),
    "ppo": Style("PPO", "#ff7f0e", "MFRL"),
}
assert set(METHODS) == set(AGENTS), "every method of agents/params.py needs a style here"
# Curves of one method (an ablation figure) take these, in the experiment's order.
# A method's ablations beside other methods keep its colour and take these, in the experiment's order.
LINESTYLES = ("-", "--", "-.", ":")
VARIANT_COLOURS = ("#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")
