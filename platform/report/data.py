"""What a report is drawn from: an experiment's design (its declared rows and seeds) and its runs in
MLflow, read in batches (one query per metric for all runs, not one per run)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from agents import PAPER_METHOD
from platform import tracking
from platform.config import CONF_DIR, compose, experiment_pairs, group_options
from platform.report.style import LINESTYLES, MARKERS, METHODS, VARIANT_COLOURS
from platform.tiers import TIERS  # per-tier evaluation metrics: eval/<tier>/success_once

SUCCESS = "success_once"  # the figures' success rate: an evaluation episode that succeeded at any step
RETURN, STILL_RETURN = "eval/return", "floor/still/return"  # a run's return, and holding still's (logged once)
CLAIM_METRICS = {"eval/success_once": "final success", RETURN: "final return"}  # what claims are judged on
LEFT_OUT = ("FAILED", "KILLED", "RUNNING", "SCHEDULED")  # counted, never drawn
BULK_RESULTS = 25000  # an MLflow server answers at most this many points per bulk request
EXPORTED_RUNS, EXPORTED_METRICS = "runs.csv", "metrics.csv.gz"  # an export's two files (MlflowSource.export)


class ReportError(Exception):
    """Nothing to draw, or a store that does not answer; the message is one line and says what to do."""


@dataclass(frozen=True)
class Row:
    """One curve: a method with an ablation."""
    method: str
    ablation: str
    label: str
    colour: str
    linestyle: str  # a method's ablations, beside other methods, keep its colour and change the line
    on_top: bool  # CG-THWM's full method is drawn above the others
    marker: str = "o"  # each row its own, so that no curve is told by its colour alone


@dataclass
class Design:
    """An experiment's rows and seeds: declared in conf/experiment/, or (an MLflow experiment
    launched without one) whatever the runs hold."""
    name: str
    figure: str
    title: str
    rows: list[Row]
    seeds: int
    mlflow_experiment: str
    launch: str = "python -m platform.run"  # the command that launches it
    claims: list[tuple[str, Row, Row]] = field(default_factory=list)  # (name, better, worse)


def declared_experiments() -> list[str]:
    return group_options("experiment")


def _ablation_label(name: str) -> str:
    return OmegaConf.load(CONF_DIR / "ablation" / f"{name}.yaml").ablation.label


def make_rows(pairs: list[tuple[str, str]]) -> list[Row]:
    """Labels and colours: by method when methods differ (a method's ablations then by line style),
    by variant when one method's ablations do."""
    methods = list(dict.fromkeys(m for m, _ in pairs))
    ablations = list(dict.fromkeys(a for _, a in pairs))
    rows = []
    for method, ablation in pairs:
        style = METHODS[method]
        own = [a for m, a in pairs if m == method]  # this method's ablations, in order
        if len(ablations) == 1 and ablation == "none" or len(methods) > 1 and own == ["none"]:
            label = style.label
        elif len(methods) == 1:
            label = _ablation_label(ablation)
        else:
            label = f"{style.label}, {_ablation_label(ablation)}"
        colour = style.colour if len(methods) > 1 else VARIANT_COLOURS[ablations.index(ablation) % len(VARIANT_COLOURS)]
        linestyle = LINESTYLES[own.index(ablation) % len(LINESTYLES)] if len(methods) > 1 else "-"
        rows.append(Row(method, ablation, label, colour, linestyle, on_top=(method == PAPER_METHOD and ablation == "none"),
                        marker=MARKERS[len(rows) % len(MARKERS)]))
    return rows


def declared_design(name: str) -> Design:
    cfg = compose([f"+experiment={name}"])
    exp = cfg.experiment
    rows = make_rows(experiment_pairs(exp))
    by_pair = {f"{row.method}/{row.ablation}": row for row in rows}
    claims = [(c.name, by_pair[c.better], by_pair[c.worse]) for c in exp.get("claims") or []]
    return Design(exp.name, exp.figure, exp.title, rows, int(exp.seeds), mlflow_experiment=cfg.tracking.experiment,
                  launch=f"python -m platform.run -m +experiment={name}", claims=claims)


def adhoc_design(mlflow_experiment: str, runs: pd.DataFrame) -> Design:
    pairs = list(dict.fromkeys(zip(runs.method, runs.ablation)))
    pairs.sort(key=lambda p: (list(METHODS).index(p[0]) if p[0] in METHODS else len(METHODS), p[1] != "none", p[1]))
    seeds = int(runs[runs.status == "FINISHED"].groupby(["method", "ablation"]).seed.nunique().max())
    return Design(mlflow_experiment, "", mlflow_experiment, make_rows(pairs), seeds,
                  mlflow_experiment=mlflow_experiment)


@dataclass
class Runs:
    """The runs of one experiment and budget: ``table`` one row per run (the newest finished run
    per row and seed is ``used``), ``curves`` per metric the used runs' (run_id, step, value) points."""
    table: pd.DataFrame
    curves: dict[str, pd.DataFrame] = field(default_factory=dict)
    _by_run: dict = field(default_factory=dict)

    def points(self, key: str, run_id: str) -> pd.DataFrame:
        """One run's (step, value) points of metric ``key``, in step order (empty if it logged none)."""
        if key not in self._by_run:
            self._by_run[key] = {r: group for r, group in self.curves[key].groupby("run_id")}
        return self._by_run[key].get(run_id, self.curves[key].iloc[:0])


def client_for(uri: str):
    from mlflow.tracking import MlflowClient

    if uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///"):]).is_file():  # reading creates none
        raise ReportError(f"no MLflow store at {uri[len('sqlite:///'):]}; launch a run first "
                          "(python -m platform.run) or pass --tracking-uri of the store that holds the runs")
    try:
        tracking.check_reachable(uri)
    except tracking.TrackingUnavailable as exc:
        raise ReportError(str(exc)) from None
    return MlflowClient(tracking_uri=uri)


TABLE_COLUMNS = ["run_id", "status", "start_time", "end_time", "method", "ablation", "seed", "budget", "git_commit", "params"]


NEEDED_PARAMS = ("budget.eval_every", "budget.total_steps")  # the curves' common step grid


def _mark_used(table: pd.DataFrame) -> pd.DataFrame:
    """A rerun of a seed replaces the older run: the newest finished run per (row, seed) is used.
    A finished run without the params the curves need (logged by hand, or by an older version) is
    left out: ``lacks`` names what it lacks."""
    table["lacks"] = table.params.map(lambda p: ", ".join(k for k in NEEDED_PARAMS if k not in p))
    finished = table[(table.status == "FINISHED") & (table.lacks == "")].sort_values("start_time", ascending=False)
    newest = finished.drop_duplicates(["method", "ablation", "seed", "budget"]).run_id
    table["used"] = table.run_id.isin(set(newest))
    return table


def run_table(client, mlflow_experiment: str) -> pd.DataFrame:
    """Every platform run of the MLflow experiment (all statuses), one row each; empty if none."""
    found = client.get_experiment_by_name(mlflow_experiment)
    rows = []
    for run in tracking.all_runs(client, found.experiment_id, tracking.JOB_RUNS) if found else []:
        tags, params = run.data.tags, run.data.params
        rows.append({"run_id": run.info.run_id, "status": run.info.status, "start_time": run.info.start_time,
                     "end_time": run.info.end_time, "method": tags.get("method"), "ablation": tags.get("ablation", "none"),
                     "seed": int(tags.get("seed", -1)), "budget": tags.get("budget", "?"),
                     "git_commit": tags.get("git_commit", "unknown"), "params": params})
    return _mark_used(pd.DataFrame(rows, columns=TABLE_COLUMNS))


class MlflowSource:
    """Runs as MLflow holds them (``uri``: an embedded store or a server)."""

    def __init__(self, uri: str):
        self.where, self.client = uri, client_for(uri)

    def experiments(self) -> list[str]:
        return [e.name for e in self.client.search_experiments() if e.name != "Default"]

    def run_table(self, mlflow_experiment: str) -> pd.DataFrame:
        return run_table(self.client, mlflow_experiment)

    def histories(self, run_ids: list[str], key: str) -> pd.DataFrame:
        return metric_histories(self.client, run_ids, key)

    def export(self, mlflow_experiment: str, out: Path) -> tuple[Path, Path]:
        """Writes the experiment's runs (one row each: status, tags, params) and every metric point they
        logged but MLflow's system metrics, so that reports can be redrawn without the store (``--from``)."""
        table = self.run_table(mlflow_experiment)
        if table.empty:
            raise ReportError(f"experiment '{mlflow_experiment}' has no runs in {self.where}; nothing to export")
        keys = sorted({k for run_id in table.run_id for k in self.client.get_run(run_id).data.metrics
                       if not k.startswith("system/")})
        points = pd.concat([self.histories(table.run_id.tolist(), key).assign(key=key) for key in keys],
                           ignore_index=True)
        out.mkdir(parents=True, exist_ok=True)
        runs_path, metrics_path = out / EXPORTED_RUNS, out / EXPORTED_METRICS
        table.drop(columns=["used", "lacks"]).assign(experiment=mlflow_experiment,
                                          params=table.params.map(json.dumps)).to_csv(runs_path, index=False)
        points[["run_id", "key", "step", "value"]].to_csv(metrics_path, index=False)
        return runs_path, metrics_path


class ExportedSource:
    """Runs as ``MlflowSource.export`` wrote them into a folder (reports/benchmarks/...)."""

    def __init__(self, folder: Path):
        if not (folder / EXPORTED_RUNS).is_file() or not (folder / EXPORTED_METRICS).is_file():
            raise ReportError(f"{folder} holds no exported runs ({EXPORTED_RUNS}, {EXPORTED_METRICS}); write them "
                              "with python -m platform.report --experiment NAME --export FOLDER")
        self.where = str(folder)
        self.table = pd.read_csv(folder / EXPORTED_RUNS, dtype={"run_id": str, "git_commit": str})
        self.table["params"] = self.table.params.map(json.loads)
        self.points = pd.read_csv(folder / EXPORTED_METRICS, dtype={"run_id": str})

    def experiments(self) -> list[str]:
        return sorted(self.table.experiment.unique())

    def run_table(self, mlflow_experiment: str) -> pd.DataFrame:
        rows = self.table[self.table.experiment == mlflow_experiment][TABLE_COLUMNS].reset_index(drop=True)
        return _mark_used(rows)

    def histories(self, run_ids: list[str], key: str) -> pd.DataFrame:
        points = self.points[(self.points.key == key) & self.points.run_id.isin(run_ids)]
        return points[["run_id", "step", "value"]].reset_index(drop=True)


def metric_histories(client, run_ids: list[str], key: str) -> pd.DataFrame:
    """(run_id, step, value) of metric ``key`` for all ``run_ids``, in one query on a database store
    and in requests of many runs on a server."""
    from mlflow.store.tracking.rest_store import RestStore
    from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore

    store = client._tracking_client.store  # MlflowClient has no bulk read; its store does
    if isinstance(store, SqlAlchemyStore):
        return _database_histories(store, run_ids, key)
    if isinstance(store, RestStore):
        points = _rest_histories(store, run_ids, key)
    else:
        points = [(run_id, m.step, m.value) for run_id in run_ids for m in client.get_metric_history(run_id, key)]
    return pd.DataFrame(points, columns=["run_id", "step", "value"])


def _database_histories(store, run_ids: list[str], key: str) -> pd.DataFrame:
    """One SELECT on MLflow's ``metrics`` table: building an MLflow entity per point costs ~25 us,
    which for 100 runs x 500 points x 4 metrics is most of the read."""
    from sqlalchemy import bindparam, text

    query = text("SELECT run_uuid AS run_id, step, value, is_nan FROM metrics "
                 "WHERE key = :key AND run_uuid IN :run_ids").bindparams(bindparam("run_ids", expanding=True))
    frames = []
    with store.engine.connect() as connection:
        for i in range(0, len(run_ids), 500):  # the database's limit on bound parameters
            frames.append(pd.read_sql(query, connection, params={"key": key, "run_ids": list(run_ids[i:i + 500])}))
    points = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["run_id", "step", "value",
                                                                                        "is_nan"])
    points.loc[points.is_nan.astype(bool), "value"] = np.nan  # MLflow stores NaN as 0 with a flag
    return points.drop(columns="is_nan")


def _rest_histories(store, run_ids: list[str], key: str, per_request: int = 40) -> list[tuple]:
    """The UI's bulk endpoint: at most 100 runs and BULK_RESULTS points a request; a full answer may
    be cut, so that request is split in two."""
    from mlflow.utils.rest_utils import http_request

    points, pending = [], [list(run_ids[i:i + per_request]) for i in range(0, len(run_ids), per_request)]
    while pending:
        chunk = pending.pop()
        response = http_request(store.get_host_creds(), "/ajax-api/2.0/mlflow/metrics/get-history-bulk", "GET",
                                params={"run_id": chunk, "metric_key": key, "max_results": BULK_RESULTS})
        response.raise_for_status()
        metrics = response.json().get("metrics", [])
        if len(metrics) >= BULK_RESULTS and len(chunk) > 1:
            pending += [chunk[:len(chunk) // 2], chunk[len(chunk) // 2:]]
            continue
        points += [(m["run_id"], m.get("step", 0), m["value"]) for m in metrics]
    return points


def load_runs(source, table: pd.DataFrame, extra: tuple[str, ...] = ()) -> Runs:
    """The used runs' success curves (``source``: an MlflowSource or ExportedSource): overall and, where
    logged, per tier; their return, holding still's on the same evaluation episodes, and ``extra``."""
    used = table[table.used].run_id.tolist()
    runs = Runs(table)
    for key in [f"eval/{SUCCESS}", *CLAIM_METRICS, STILL_RETURN, *extra] + [f"eval/{tier}/{SUCCESS}" for tier in TIERS]:
        if key in runs.curves:
            continue
        history = source.histories(used, key) if used else pd.DataFrame(columns=["run_id", "step", "value"])
        if len(history) or key == f"eval/{SUCCESS}":
            runs.curves[key] = history.sort_values(["run_id", "step"]).drop_duplicates(["run_id", "step"], keep="last")
    return runs
