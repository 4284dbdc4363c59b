"""``make figures`` / ``python -m platform.report``: the paper's figures and tables from the runs in MLflow.

For each experiment (conf/experiment/, or an MLflow experiment launched without one) and each
budget its runs used, writes under ``--out`` (reports/figures/) ``<experiment>/<budget>/``:
``<experiment>.{png,pdf,csv}`` (success against steps; ``_tiers`` per ComplexPeg-Hole tier, ``--tier`` one of
them; ``_<metric>`` with ``--metric``; ``_return`` the return
beside holding still's), ``claims.{md,csv}`` (an experiment's declared claims),
``profiles.{png,csv}``, ``results.{md,tex,csv}``, ``table1.{md,tex}`` and ``runs.csv``; and
``index.md`` listing them with the run ids and commits they were drawn from.

Curves: each run's evaluations are interpolated linearly onto a common grid (multiples of the
coarsest ``budget.eval_every``, up to the longest budget), never extrapolated past a run's last
evaluation; the mean over the runs present at each step, shaded: ``stats.BAND`` (the CSVs also hold
the std, ddof=0). A row's runs: the newest FINISHED run per seed; failed, killed and unfinished runs,
and finished ones without the params the step grid needs, are left out and counted.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from platform import tracking
from platform.config import REPO_ROOT
from platform.report import figures, stats, tables
from platform.report.data import (LEFT_OUT, RETURN, STILL_RETURN, SUCCESS, TIERS, Design, ExportedSource, MlflowSource,
                                  ReportError, adhoc_design, declared_design, declared_experiments, load_runs)

DEFAULT_OUT = REPO_ROOT / "reports" / "figures"
PROFILE_TAUS = np.linspace(0, 1, 101)


def _left_out(table) -> str:
    counts = table.status.value_counts()
    found = [f"{counts[s]} {s.lower()}" for s in LEFT_OUT if s in counts]
    lacking = table[(table.status == "FINISHED") & (table.lacks != "")]
    found += [f"{n} finished without {lacks}" for lacks, n in lacking.lacks.value_counts().items()]
    return ("left out, not drawn: " + ", ".join(found)) if found else ""


def write_experiment(design: Design, runs, budget: str, out: Path, reps: int, metric: str | None = None,
                     tier: str | None = None) -> list[Path]:
    """Every figure and table of one experiment at one budget; returns the files written. ``metric``:
    also its curves (``<experiment>_<metric>``); ``tier``: the tier panels show that one only."""
    out.mkdir(parents=True, exist_ok=True)
    per_row = {row.label: len(stats.row_runs(runs, row)) for row in design.rows}
    tiers = [t for t in TIERS if f"eval/{t}/{SUCCESS}" in runs.curves and tier in (None, t)]
    paths = _write_curves(design, runs, budget, out, per_row, tiers)
    if metric is not None:
        paths += _write_metric(design, runs, budget, out, per_row, metric)
    paths += _write_results(design, runs, budget, out, per_row, tiers, reps)
    if design.claims:
        claims = stats.claims(design, runs, reps)
        claims.to_csv(out / "claims.csv", index=False)
        (out / "claims.md").write_text(
            f"# {design.figure or design.name}: the claims (budget={budget})\n\nEach run's last evaluation; "
            f"IQM and P(better > worse) with 95% stratified-bootstrap intervals ({reps} resamples, rliable).\n\n"
            + tables.markdown(tables.claims_display(claims)))
        paths += [out / "claims.md", out / "claims.csv"]
    setup = tables.table_one(design, runs)
    (out / "table1.md").write_text(f"# Table I: experimental setup of {design.name} (budget={budget})\n\n"
                                   "Read from the runs' logged configs.\n\n" + tables.markdown(setup))
    (out / "table1.tex").write_text(tables.latex(setup, f"Experimental setup ({design.name}, budget={budget})"))
    runs.table.drop(columns=["params"]).to_csv(out / "runs.csv", index=False)
    return paths + [out / "table1.md", out / "table1.tex", out / "runs.csv"]


def _write_curves(design: Design, runs, budget: str, out: Path, per_row: dict, tiers: list[str]) -> list[Path]:
    """Success against steps, overall and (ComplexPeg-Hole) a panel per tier, each with its CSV."""
    grid = stats.step_grid(runs.table[runs.table.used])
    left_out = _left_out(runs.table)
    overall = stats.summarize(design, runs, f"eval/{SUCCESS}", grid)
    overall.to_csv(out / f"{design.name}.csv", index=False)
    scope = ", all tiers" if tiers else ""
    figure = figures.curves_figure(design, {"all tiers" if tiers else "": overall}, per_row, budget, left_out,
                                   ylabel=f"success rate (eval/{SUCCESS}{scope})")
    paths = figures.save(figure, out / design.name) + [out / f"{design.name}.csv"]
    if RETURN in runs.curves and len(runs.curves[RETURN]):  # the return, beside holding still's
        returns = stats.summarize(design, runs, RETURN, grid)
        returns.to_csv(out / f"{design.name}_return.csv", index=False)
        still = runs.curves.get(STILL_RETURN)
        floor = float(still.value.mean()) if still is not None and len(still) else None
        figure = figures.curves_figure(design, {"all tiers" if tiers else "": returns}, per_row, budget, left_out,
                                       ylabel=f"return ({RETURN}{scope})", ylim=None, floor=floor)
        paths += figures.save(figure, out / f"{design.name}_return") + [out / f"{design.name}_return.csv"]
    if tiers:
        panels = {f"tier: {t}": stats.summarize(design, runs, f"eval/{t}/{SUCCESS}", grid) for t in tiers}
        for tier, summary in zip(tiers, panels.values()):
            summary.insert(0, "tier", tier)
        pd.concat(panels.values()).to_csv(out / f"{design.name}_tiers.csv", index=False)
        figure = figures.curves_figure(design, panels, per_row, budget, left_out,
                                       ylabel=[f"success rate (eval/{t}/{SUCCESS})" for t in tiers])
        paths += figures.save(figure, out / f"{design.name}_tiers") + [out / f"{design.name}_tiers.csv"]
    return paths


def _write_metric(design: Design, runs, budget: str, out: Path, per_row: dict, metric: str) -> list[Path]:
    """``--metric``: any metric the runs logged per evaluation, against steps."""
    if not len(runs.curves.get(metric, [])):
        raise ReportError(f"--metric {metric}: no run of {design.name} (budget={budget}) logged it; e.g. "
                          f"--metric eval/return or eval/success_at_end (the keys are in docs/tracking.md)")
    summary = stats.summarize(design, runs, metric, stats.step_grid(runs.table[runs.table.used]))
    stem = out / f"{design.name}_{metric.replace('/', '_')}"
    summary.to_csv(stem.with_suffix(".csv"), index=False)
    bounded = summary["mean"].between(0, 1).all()  # a rate keeps the success figures' axis
    figure = figures.curves_figure(design, {"": summary}, per_row, budget, _left_out(runs.table), ylabel=metric,
                                   ylim=(-0.03, 1.03) if bounded else None)
    return figures.save(figure, stem) + [stem.with_suffix(".csv")]


def _write_results(design: Design, runs, budget: str, out: Path, per_row: dict, tiers: list[str],
                   reps: int) -> list[Path]:
    """Final success: a results block overall and one per tier; performance profiles overall."""
    reference = stats.reference(design).label
    blocks, scores = [], {}
    for scope, key in [("overall", f"eval/{SUCCESS}")] + [(t, f"eval/{t}/{SUCCESS}") for t in tiers]:
        scores[scope] = stats.final_scores(design, runs, key)
        blocks.append(stats.results(design, scores[scope], reps).assign(scope=scope))
    pd.concat(blocks, ignore_index=True).to_csv(out / "results.csv", index=False)
    md = [f"# {design.figure or design.name}: final success (budget={budget})\n",
          f"Each run's last evaluation; IQM and P({reference} > row) with 95% stratified-bootstrap intervals "
          f"({reps} resamples, rliable). n: the rows' finished runs of the declared seeds.\n"]
    tex = []
    for block in blocks:
        display, scope = tables.results_display(block, reference), block.scope.iloc[0]
        md += [f"\n## {scope}\n", tables.markdown(display)]
        tex.append(tables.latex(display, f"{design.title}: final success ({scope}, budget={budget})"))
    left_out = _left_out(runs.table)
    (out / "results.md").write_text("".join(md) + (f"\n{left_out}.\n" if left_out else ""))
    (out / "results.tex").write_text("\n".join(tex))
    profiles = stats.performance_profiles(scores["overall"], PROFILE_TAUS, reps)
    profiles.to_csv(out / "profiles.csv", index=False)
    title = f"{design.figure or design.name}: performance profiles of final success (budget={budget})"
    return ([out / "results.md", out / "results.tex", out / "results.csv", out / "profiles.csv"]
            + figures.save(figures.profiles_figure(design, profiles, per_row, title), out / "profiles"))


def _index_section(design: Design, budget: str, runs, paths: list[Path], out: Path) -> str:
    table = runs.table
    used = table[table.used].sort_values(["method", "ablation", "seed"])
    lines = [f"## {design.figure + ': ' if design.figure else ''}{design.name}, budget={budget}\n",
             "Files: " + ", ".join(f"[{p.name}]({p.relative_to(out).as_posix()})" for p in paths) + "\n",
             f"Drawn from {len(used)} runs at commits {', '.join(sorted(set(used.git_commit)))}; "
             f"{_left_out(table) or 'none left out'}.\n",
             "Minutes: from the run's start to its end (a resumed run's include the time it was stopped).\n",
             "| method | ablation | seed | minutes | run id | commit |", "|---|---|---|---|---|---|"]
    lines += [f"| {r.method} | {r.ablation} | {r.seed} | {(r.end_time - r.start_time) / 60000:.1f} | {r.run_id} | "
              f"{r.git_commit} |" for r in used.itertuples()]
    missing = [row.label for row in design.rows if not len(stats.row_runs(runs, row))]
    if missing:
        lines.append(f"\nDeclared but without a finished run: {', '.join(missing)}.")
    return "\n".join(lines) + "\n"


def report(experiments: list[str] | None, source, out: Path, reps: int, metric: str | None = None,
           tier: str | None = None) -> list[Path]:
    """Writes every figure and table; ``experiments`` None: every experiment in the store with a finished run.
    ``source``: an MlflowSource or an ExportedSource; ``metric``, ``tier``: as ``write_experiment``."""
    if tier is not None and tier not in TIERS:
        raise ReportError(f"--tier {tier}: ComplexPeg-Hole's tiers are {', '.join(TIERS)}")
    uri = source.where
    declared = declared_experiments()
    in_store = source.experiments()
    if experiments:
        for name in experiments:
            if name not in declared and name not in in_store:
                raise ReportError(f"unknown experiment '{name}': choose one of {', '.join(declared)} (conf/experiment/)"
                                  + (f" or an MLflow experiment in {uri}: {', '.join(in_store)}" if in_store else ""))
    if experiments:
        targets = [(name, declared_design(name) if name in declared else None) for name in experiments]
    else:
        targets = [(name, declared_design(name)) for name in declared]
        covered = {design.mlflow_experiment for _, design in targets}
        targets += [(name, None) for name in in_store if name not in covered]
    written, sections = [], []
    for name, design in targets:
        table = source.run_table(design.mlflow_experiment if design else name)
        finished = table[table.used]
        if finished.empty:
            if experiments:
                launch = (design or Design).launch  # an MLflow experiment without a design: the default
                counts = table.status.value_counts().to_dict()
                raise ReportError(f"experiment '{name}' has no finished run in {uri} ({counts or 'no runs'}); "
                                  f"launch it: {launch} (budget=smoke for a dry run)")
            continue
        design = design or adhoc_design(name, table)
        for budget in sorted(finished.budget.unique()):
            runs = load_runs(source, table[table.budget == budget], extra=(metric,) if metric else ())
            target = out / design.name / budget
            paths = write_experiment(design, runs, budget, target, reps, metric, tier)
            written += paths
            sections.append(_index_section(design, budget, runs, paths, out))
    if not written:
        raise ReportError(f"no finished run in any experiment in {uri}; launch one, e.g. "
                          "python -m platform.run -m +experiment=fig6_ablations budget=smoke seed=0-1")
    index = out / "index.md"
    index.write_text("# Figures and tables\n\nWritten by `make figures` (`python -m platform.report`) from "
                     f"the runs in `{uri}`; regenerate, do not edit.\n\n" + "\n".join(sections))
    return written + [index]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", action="append", help="a conf/experiment/ name or an MLflow experiment "
                        "(repeatable; default: every experiment with a finished run)")
    parser.add_argument("--tracking-uri", help="default: the config's tracking.uri (the embedded store)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--bootstrap-reps", type=int, default=2000, help="stratified-bootstrap resamples")
    parser.add_argument("--metric", help="also draw this evaluation metric against steps (e.g. eval/return, "
                        "eval/success_at_end): <experiment>_<metric>.png")
    parser.add_argument("--tier", help="the tier panels show this ComplexPeg-Hole tier only (easy, medium, hard)")
    parser.add_argument("--export", type=Path, metavar="FOLDER", help="instead of drawing: write the --experiment's "
                        "runs and metric histories into FOLDER (runs.csv, metrics.csv.gz)")
    parser.add_argument("--from", dest="source", type=Path, metavar="FOLDER",
                        help="draw from an --export folder instead of MLflow")
    args = parser.parse_args(argv)
    if args.bootstrap_reps < 1:
        print(f"error: --bootstrap-reps must be at least 1 (got {args.bootstrap_reps}); the default is 2000",
              file=sys.stderr)
        raise SystemExit(2)
    if args.export and (not args.experiment or len(args.experiment) != 1 or args.source):
        print("error: --export writes one MLflow experiment's runs: give one --experiment (and no --from)",
              file=sys.stderr)
        raise SystemExit(2)
    started = time.perf_counter()
    try:
        source = ExportedSource(args.source) if args.source else MlflowSource(tracking.resolve_uri(args.tracking_uri))
        if args.export:
            written = source.export(args.experiment[0], args.export)
            print(f"exported {args.experiment[0]} from {source.where}: {', '.join(map(str, written))}")
            return
        paths = report(args.experiment, source, args.out, args.bootstrap_reps, args.metric, args.tier)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2)
    print(f"wrote {len(paths)} files under {args.out} in {time.perf_counter() - started:.1f} s; "
          f"see {args.out / 'index.md'}")
