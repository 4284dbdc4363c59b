"""Table I (the experimental setup, read from the runs' logged configs) and the results table, in
Markdown and LaTeX."""
from __future__ import annotations

import numpy as np
import pandas as pd

from platform.report.data import Design, Runs
from platform.report.stats import row_runs
from platform.report.style import METHODS

# Table I's columns from the logged config; method.demo_count is absent for methods without demonstrations.
SETUP = {"Env": "env.id", "Reward": "env.reward_mode", "Demos": "method.demo_count",
         "Interactions": "budget.total_steps", "Episode length": "env.max_episode_steps",
         "Eval episodes": "budget.eval_episodes"}
ABSENT = {"method.demo_count": "0"}  # any other key a run lacks shows as —
# DEMO³ trains on its stage reward (agents/demo3.py), not on the env's: its Reward cell says so.
OWN_REWARD = "method.reward_learning"


def _setup_value(params: dict, key: str) -> str:
    if key == "env.reward_mode" and OWN_REWARD in params:
        return f"sparse stages ({params[OWN_REWARD]})"
    return params.get(key, ABSENT.get(key, "—"))


def _steps(text: str) -> str:
    value = int(text)
    for unit, size in (("M", 10**6), ("k", 10**3)):
        if value >= size and value % (size // 10) == 0:
            return f"{value / size:g}{unit}"
    return str(value)


def table_one(design: Design, runs: Runs) -> pd.DataFrame:
    """A row per design row; each cell is the value its runs logged (several values: all of them)."""
    rows = []
    for row in design.rows:
        used = row_runs(runs, row)
        entry = {"Method": row.label, "Class": METHODS[row.method].family}
        for column, key in SETUP.items():
            values = sorted({_setup_value(p, key) for p in used.params})
            if key == "budget.total_steps":
                values = [_steps(v) if v.isdigit() else v for v in values]
            entry[column] = " / ".join(values) if values else "—"
        entry["Seeds"] = f"{len(used)} of {design.seeds}" + ("" if len(used) else " (not run)")
        rows.append(entry)
    return pd.DataFrame(rows)


def _number(value: float) -> str:
    return "—" if np.isnan(value) else f"{value:.2f}"


def _interval(point: float, low: float, high: float) -> str:
    return "—" if np.isnan(point) else f"{point:.2f} [{low:.2f}, {high:.2f}]"


def results_display(results: pd.DataFrame, reference: str) -> pd.DataFrame:
    """The results as text: n of declared, mean ± std, IQM [95% CI], P(reference > row) [95% CI]."""
    return pd.DataFrame({
        "Method": results.label,
        "n": [f"{n} of {d}" for n, d in zip(results.n, results.n_declared)],
        "final success (mean ± std)": ["—" if np.isnan(m) else f"{m:.2f} ± {s:.2f}"
                                       for m, s in zip(results["mean"], results["std"])],
        "IQM [95% CI]": [_interval(*v) for v in zip(results.iqm, results.iqm_low, results.iqm_high)],
        f"P({reference} > row) [95% CI]": [_interval(*v) for v in zip(results.p_improve, results.p_low,
                                                                         results.p_high)],
    })


def claims_display(claims: pd.DataFrame) -> pd.DataFrame:
    """The claims as text: each side's mean and IQM [95% CI] with its seeds, and P(better > worse) [95% CI]."""
    return pd.DataFrame({
        "claim": claims.claim, "metric": claims.metric,
        "better (seeds): mean, IQM [95% CI]": [
            f"{r.better} ({r.n_better} of {r.n_declared}): {_number(r.better_mean)}, "
            f"{_interval(r.better_iqm, r.better_iqm_low, r.better_iqm_high)}" for r in claims.itertuples()],
        "worse (seeds): mean, IQM [95% CI]": [
            f"{r.worse} ({r.n_worse} of {r.n_declared}): {_number(r.worse_mean)}, "
            f"{_interval(r.worse_iqm, r.worse_iqm_low, r.worse_iqm_high)}" for r in claims.itertuples()],
        "P(better > worse) [95% CI]": [_interval(r.p_improve, r.p_low, r.p_high) for r in claims.itertuples()],
    })


def markdown(table: pd.DataFrame) -> str:
    cells = [[str(v) for v in row] for row in table.itertuples(index=False)]
    lines = ["| " + " | ".join(table.columns) + " |", "|" + "---|" * len(table.columns)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in cells]) + "\n"


def _latex_escape(text: str) -> str:
    for char, escaped in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                          ("±", r"$\pm$"), ("³", r"$^3$"), (">", r"$>$"), ("—", "--")):
        text = text.replace(char, escaped)
    return text


def latex(table: pd.DataFrame, caption: str) -> str:
    header = " & ".join(_latex_escape(c) for c in table.columns)
    body = "\n".join("    " + " & ".join(_latex_escape(str(v)) for v in row) + r" \\"
                     for row in table.itertuples(index=False))
    return (f"\\begin{{table}}[t]\n  \\centering\n  \\caption{{{_latex_escape(caption)}}}\n"
            f"  \\begin{{tabular}}{{{'l' * len(table.columns)}}}\n    \\hline\n    {header} \\\\\n    \\hline\n"
            f"{body}\n    \\hline\n  \\end{{tabular}}\n\\end{{table}}\n")
