"""``make figures`` (platform/report/) on MLflow stores with known curves: the numbers beside each
figure, the robust statistics, missing and left-out runs, Table I, and its one-line errors."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient
from scipy import stats as scipy_stats

from platform.bench.report import log_run
from platform.report import build, data, stats
from platform.tracking import JOB_RUNS  # the jobs' runs, not a multirun's parent
from tests.helpers import ROOT, mlflow_server, run_platform, sqlite_uri

STEPS = np.arange(100, 1001, 100)
FIG6_ROWS = ["none", "haptic", "curriculum", "window_1"]


def known_success(row: int, seed: int, steps=STEPS) -> np.ndarray:
    """Rising to 0.9 - 0.2 row + 0.02 seed at the last step: the full method (row 0) best."""
    return np.clip(steps / steps[-1] * (0.9 - 0.2 * row) + 0.02 * seed, 0, 1)


def params(env_id="ComplexPegHole-v1", total=1000, every=100) -> dict:
    return {"env.id": env_id, "env.reward_mode": "dense", "env.max_episode_steps": 100,
            "budget.total_steps": total, "budget.eval_every": every, "budget.eval_episodes": 20}


def tags(method, ablation, seed, budget="paper") -> dict:
    return {"method": method, "ablation": ablation, "seed": seed, "budget": budget, "git_commit": "abc123"}


def curves(row: int, seed: int) -> dict:
    overall = known_success(row, seed)
    return {"eval/success_once": (STEPS, overall), "eval/easy/success_once": (STEPS, np.clip(overall + 0.1, 0, 1)),
            "eval/medium/success_once": (STEPS, overall), "eval/hard/success_once": (STEPS, overall / 2)}


@pytest.fixture(scope="module")
def fig6_store(tmp_path_factory):
    """fig6_ablations: the full method 5 seeds; w/o haptics seeds 0-3 only; w/o curriculum 5 seeds
    plus a failed and a killed run; window 1 with seed 0 run twice (the newer one counts)."""
    tmp = tmp_path_factory.mktemp("fig6")
    uri = sqlite_uri(tmp / "mlflow.db")
    client = MlflowClient(uri)
    experiment = client.create_experiment("fig6_ablations")
    stale = {"eval/success_once": (STEPS, np.zeros(len(STEPS)))}
    log_run(client, experiment, tags("cgthwm", "window_1", 0), params(), stale)  # older: replaced
    log_run(client, experiment, tags("cgthwm", "curriculum", 0), params(), stale, status="FAILED")
    log_run(client, experiment, tags("cgthwm", "curriculum", 1), params(), stale, status="KILLED")
    for row, ablation in enumerate(FIG6_ROWS):
        for seed in range(4 if ablation == "haptic" else 5):
            log_run(client, experiment, tags("cgthwm", ablation, seed), params(), curves(row, seed))
    out = tmp / "figures"
    paths = build.report(["fig6_ablations"], data.MlflowSource(uri), out, reps=500)
    return uri, out / "fig6_ablations" / "paper", paths


def test_curves_csv_holds_means_stds_intervals_and_seed_counts_over_the_known_curves(fig6_store):
    _, out, _ = fig6_store
    written = pd.read_csv(out / "fig6_ablations.csv")
    labels = {"none": "full method", "haptic": "w/o haptics", "curriculum": "w/o curriculum",
              "window_1": "window k = 1 (single frame)"}
    for row, ablation in enumerate(FIG6_ROWS):
        seeds = range(4 if ablation == "haptic" else 5)
        values = np.array([known_success(row, s) for s in seeds])
        curve = written[written.label == labels[ablation]].sort_values("step")
        np.testing.assert_array_equal(curve.step, STEPS)
        np.testing.assert_allclose(curve["mean"], values.mean(axis=0), atol=1e-12)
        np.testing.assert_allclose(curve["std"], values.std(axis=0, ddof=0), atol=1e-12)
        # the figure's shading: Student's t 95% interval of the mean over the seeds
        half = scipy_stats.t.ppf(0.975, len(seeds) - 1) * values.std(axis=0, ddof=1) / np.sqrt(len(seeds))
        np.testing.assert_allclose(curve["ci_high"] - curve["mean"], half, atol=1e-12)
        np.testing.assert_allclose(curve["mean"] - curve["ci_low"], half, atol=1e-12)
        assert set(curve.n) == {len(seeds)} and set(curve.n_declared) == {5}
    tiers = pd.read_csv(out / "fig6_ablations_tiers.csv")
    hard = tiers[(tiers.tier == "hard") & (tiers.label == "full method")].sort_values("step")
    np.testing.assert_allclose(hard["mean"], np.mean([known_success(0, s) / 2 for s in range(5)], axis=0))


def test_results_hold_iqm_intervals_and_the_probability_of_improvement(fig6_store):
    _, out, _ = fig6_store
    results = pd.read_csv(out / "results.csv")
    overall = results[results.scope == "overall"].set_index("label")
    full = 0.9 + 0.02 * np.arange(5)  # the full method's final successes
    assert overall.loc["full method", "iqm"] == pytest.approx(scipy_stats.trim_mean(full, 0.25))
    assert overall.loc["full method", "iqm"] == pytest.approx(0.94)  # the middle three of five
    assert overall.loc["full method", "mean"] == pytest.approx(full.mean())
    assert overall.loc["full method", "std"] == pytest.approx(full.std())
    for label, row in overall.iterrows():
        assert row.iqm_low <= row.iqm <= row.iqm_high, label
    assert full.min() <= overall.loc["full method", "iqm_low"] and overall.loc["full method", "iqm_high"] <= full.max()
    assert overall.loc["w/o haptics", "n"] == 4 and overall.loc["w/o haptics", "n_declared"] == 5
    # Every run of the full method beats every run of each ablation: P = 1, and its interval too.
    others = overall.drop(index="full method")
    assert (others.p_improve == 1).all() and (others.p_low == 1).all()
    assert np.isnan(overall.loc["full method", "p_improve"])
    assert set(results.scope) == {"overall", "easy", "medium", "hard"}
    profiles = pd.read_csv(out / "profiles.csv")
    def fraction(label, tau):  # of the row's runs whose final success exceeds tau
        return profiles[(profiles.label == label) & np.isclose(profiles.tau, tau)].fraction.item()

    assert fraction("full method", 0.8) == 1 and fraction("w/o haptics", 0.8) == 0  # 0.9-0.98 vs 0.7-0.76
    assert fraction("w/o haptics", 0.73) == pytest.approx(2 / 4)  # 0.74 and 0.76 of 0.70-0.76
    markdown = (out / "results.md").read_text()
    assert "4 of 5" in markdown and "1 failed" in markdown and "1 killed" in markdown


def test_table_one_is_read_from_the_logged_configs(fig6_store):
    _, out, _ = fig6_store
    table = (out / "table1.md").read_text()
    assert "| full method | MBRL | ComplexPegHole-v1 | dense | 0 | 1k | 100 | 20 | 5 of 5 |" in table
    assert "| w/o haptics | MBRL | ComplexPegHole-v1 | dense | 0 | 1k | 100 | 20 | 4 of 5 |" in table
    latex = (out / "table1.tex").read_text()
    assert r"\begin{tabular}" in latex and "4 of 5" in latex


def test_index_lists_every_file_with_its_runs_and_commits(fig6_store):
    _, out, paths = fig6_store
    index = (out.parents[1] / "index.md").read_text()
    for path in paths:
        if path.name != "index.md":
            assert path.exists() and path.stat().st_size > 0, path
            assert path.relative_to(out.parents[1]).as_posix() in index
    runs = pd.read_csv(out / "runs.csv")
    assert runs.used.sum() == 19 and len(runs) == 22  # 5 + 4 + 5 + 5 used; an older rerun, a failure, a kill
    for run_id in runs[runs.used].run_id:
        assert run_id in index
    assert "abc123" in index and "1 failed, 1 killed" in index
    assert "| method | ablation | seed | minutes | run id | commit |" in index
    assert (runs.end_time >= runs.start_time).all()  # what each run cost, from MLflow's own times


def test_the_figure_draws_the_csv_with_cgthwm_on_top(fig6_store):
    _, out, _ = fig6_store
    design = data.declared_design("fig6_ablations")
    uri = fig6_store[0]
    source = data.MlflowSource(uri)
    table = source.run_table("fig6_ablations")
    runs = data.load_runs(source, table)
    summary = stats.summarize(design, runs, "eval/success_once", stats.step_grid(table[table.used]))
    per_row = {r.label: len(stats.row_runs(runs, r)) for r in design.rows}
    from platform.report import figures

    fig = figures.curves_figure(design, {"success": summary}, per_row, "paper", "", ylabel="success rate")
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.lines}
    assert set(lines) == {"full method (n = 5 of 5)", "w/o haptics (n = 4 of 5)", "w/o curriculum (n = 5 of 5)",
                          "window k = 1 (single frame) (n = 5 of 5)"}
    full = lines["full method (n = 5 of 5)"]
    np.testing.assert_allclose(full.get_xdata(), STEPS / 1e3)  # a CPU-scale budget: steps in thousands
    assert ax.get_xlabel() == "environment steps (thousands)"
    assert full.get_zorder() == max(line.get_zorder() for line in ax.lines)


def test_declared_methods_without_runs_are_reported_missing_not_dropped(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    client = MlflowClient(uri)
    experiment = client.create_experiment("fig4_complex_peg_hole")
    for method, seeds in (("cgthwm", 5), ("sac", 3)):
        for seed in range(seeds):
            log_run(client, experiment, tags(method, "none", seed), params(), curves(0 if method == "cgthwm" else 2, seed))
    build.report(["fig4_complex_peg_hole"], data.MlflowSource(uri), tmp_path / "out", reps=200)
    out = tmp_path / "out" / "fig4_complex_peg_hole" / "paper"
    summary = pd.read_csv(out / "fig4_complex_peg_hole.csv")
    n = summary.groupby("label").n.max()
    assert n["CG-THWM (ours)"] == 5 and n["SAC"] == 3
    assert n["MoDem"] == 0 and n["DEMO³"] == 0 and n["PPO"] == 0  # declared, not run: kept with n = 0
    table = (out / "table1.md").read_text()
    assert "| MoDem | MBRL | — | — | — | — | — | — | 0 of 5 (not run) |" in table
    assert "| SAC | MFRL | ComplexPegHole-v1 | dense | 0 | 1k | 100 | 20 | 3 of 5 |" in table
    results = pd.read_csv(out / "results.csv")
    sac = results[(results.scope == "overall") & (results.label == "SAC")].iloc[0]
    assert sac.n == 3 and sac.p_improve == 1.0
    index = (tmp_path / "out" / "index.md").read_text()
    assert "Declared but without a finished run: TD-MPC2, DEMO³, MoDem, TD-MPC, PPO." in index


def test_claims_compare_their_two_rows_and_a_side_without_runs_reads_as_missing(tmp_path):
    uri = sqlite_uri(tmp_path / "mlflow.db")
    client = MlflowClient(uri)
    experiment = client.create_experiment("cpu_claims")
    for ablation, row, seeds in (("none", 0, 5), ("haptic", 2, 5)):
        for seed in range(seeds):
            history = curves(row, seed) | {data.RETURN: (STEPS, 100 * known_success(row, seed))}
            log_run(client, experiment, tags("cgthwm", ablation, seed, "cpu_tier"), params(), history)
    build.report(["cpu_claims"], data.MlflowSource(uri), tmp_path / "out", reps=200)
    out = tmp_path / "out" / "cpu_claims" / "cpu_tier"
    claims = pd.read_csv(out / "claims.csv").set_index(["claim", "metric"])
    haptics = claims.loc[("haptics help", "final return")]
    assert (haptics.n_better, haptics.n_worse, haptics.n_declared) == (5, 5, 5)
    assert haptics.p_improve == 1.0 and haptics.better_mean == pytest.approx(90 + 2 * 2)  # 0.9 + 0.02 x mean seed
    missing = claims.loc[("TD-MPC2 beats model-free", "final return")]
    assert missing.n_better == 0 and np.isnan(missing.p_improve)
    assert "| TD-MPC2 beats model-free | final return | TD-MPC2 (0 of 5): —, — | SAC (0 of 5): —, — | — |" in (
        out / "claims.md").read_text()


def test_grid_interpolates_between_a_runs_evaluations_and_never_beyond():
    points = pd.DataFrame({"step": [150, 300], "value": [0.2, 0.8]})
    np.testing.assert_allclose(stats.on_grid(points, np.array([100, 200, 300, 400])), [np.nan, 0.4, 0.8, np.nan])
    used = pd.DataFrame({"params": [{"budget.eval_every": "100", "budget.total_steps": "1000"},
                                    {"budget.eval_every": "300", "budget.total_steps": "1000"}]})
    np.testing.assert_array_equal(stats.step_grid(used), [300, 600, 900, 1000])


def test_reads_over_a_server_match_the_database_store_in_split_requests(fig6_store, tmp_path, monkeypatch):
    uri, _, _ = fig6_store
    with mlflow_server(tmp_path) as server:
        source, target = data.MlflowSource(uri), data.MlflowSource(server)
        experiment = target.client.create_experiment("fig6_ablations")
        table = source.run_table("fig6_ablations")
        expected = data.load_runs(source, table)
        for run in table[table.used].itertuples():
            history = {key: (c[c.run_id == run.run_id].step, c[c.run_id == run.run_id].value)
                       for key, c in expected.curves.items()}
            log_run(target.client, experiment, tags(run.method, run.ablation, run.seed), run.params, history)
        monkeypatch.setattr(data, "BULK_RESULTS", 25)  # 10 points a run: a request of 40 runs is split
        got = data.load_runs(target, target.run_table("fig6_ablations"))
    for key, curve in expected.curves.items():
        assert len(got.curves[key]) == len(curve)
        merge = lambda c, t: c.merge(t[["run_id", "method", "ablation", "seed"]], on="run_id").drop(columns="run_id")
        left = merge(curve, expected.table).sort_values(["method", "ablation", "seed", "step"]).reset_index(drop=True)
        right = merge(got.curves[key], got.table).sort_values(["method", "ablation", "seed", "step"]).reset_index(drop=True)
        pd.testing.assert_frame_equal(left, right, check_dtype=False)


def _report(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "platform.report", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("args, message", [
    (["--experiment", "fig9"], "unknown experiment 'fig9': choose one of cpu_claims, fig4_complex_peg_hole, "
                               "fig5_peg_insertion_side, fig6_ablations, fig7_windows"),
    (["--experiment", "fig7_windows"], "launch it: python -m platform.run -m +experiment=fig7_windows"),
    ([], "no finished run in any experiment"),
    (["--tracking-uri", "http://127.0.0.1:9"], "MLflow server http://127.0.0.1:9 is unreachable"),
    (["--tracking-uri", "sqlite:///{tmp}/missing/mlflow.db"], "no MLflow store at {tmp}/missing/mlflow.db"),
    (["--bootstrap-reps", "0"], "--bootstrap-reps must be at least 1 (got 0)"),
    (["--tier", "impossible"], "--tier impossible: ComplexPeg-Hole's tiers are easy, medium, hard"),
])
def test_bad_input_stops_in_one_line(tmp_path, args, message):
    MlflowClient(sqlite_uri(tmp_path / "empty.db")).search_experiments()  # an existing store without runs
    uri = [] if "--tracking-uri" in args else ["--tracking-uri", sqlite_uri(tmp_path / "empty.db")]
    args, message = [a.format(tmp=tmp_path) for a in args], message.format(tmp=tmp_path)
    result = _report(*args, *uri, "--out", str(tmp_path / "out"))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr
    assert not (tmp_path / "missing").exists() and not (tmp_path / "out").exists()  # nothing created


@pytest.mark.integration
def test_an_experiment_launches_its_matrix_and_make_figures_draws_it(tmp_path):
    """fig6's matrix (4 ablations) at smoke size on the point mass, then ``make figures``."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    result = run_platform("+experiment=fig6_ablations", "budget=smoke", "budget.total_steps=200", "budget.eval_every=100",
                          "seed=0", "env=point_mass_haptic",
                          "hydra/launcher=parallel", f"tracking.uri={uri}", f"hydra.sweep.dir={tmp_path / 'multirun'}")
    assert result.returncode == 0, result.stderr[-3000:]
    runs = MlflowClient(uri).search_runs([MlflowClient(uri).get_experiment_by_name("fig6_ablations").experiment_id], JOB_RUNS)
    assert sorted(r.data.tags["ablation"] for r in runs) == sorted(FIG6_ROWS)
    assert {r.data.tags["experiment"] for r in runs} == {"fig6_ablations"}
    out = tmp_path / "figures"
    made = subprocess.run(["make", "figures", f"TRACKING_URI={uri}", f"OUT={out}"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    target = out / "fig6_ablations" / "smoke"
    assert (target / "fig6_ablations.png").stat().st_size > 0
    assert "| full method | MBRL | PointMassHaptic-v0 | dense | 0 | 200 | 50 | 1 | 1 of 5 |" in (target / "table1.md").read_text()
    assert pd.read_csv(target / "runs.csv").used.sum() == 4


@pytest.mark.filterwarnings("ignore:random_state is deprecated:FutureWarning")  # arch, called by rliable
def test_vectorised_bootstrap_matches_rliables_intervals():
    """The intervals are rliable's stratified bootstrap computed at once for all resamples: on random
    scores they agree with rliable's get_interval_estimates to Monte Carlo error."""
    from rliable import library as rly, metrics

    rng = np.random.default_rng(1)
    x, y = rng.uniform(size=(7, 3)), rng.uniform(0.2, 1.0, size=(5, 3))
    reps = 20000
    _, theirs = rly.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=4000,
                                           random_state=np.random.RandomState(0))
    ours = stats.interval(stats.iqm(stats.resample(x, reps, rng)))
    np.testing.assert_allclose(ours, theirs["x"][:, 0], atol=0.02)
    _, theirs = rly.get_interval_estimates(
        {"p": [y, x]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=2000,
        random_state=np.random.RandomState(0))
    ours = stats.interval(stats.improvement(stats.resample(y, reps, rng), stats.resample(x, reps, rng)))
    np.testing.assert_allclose(ours, theirs["p"][:, 0], atol=0.03)
    point = stats.improvement(y[None], x[None])[0]
    assert point == pytest.approx(metrics.probability_of_improvement(y, x))


def test_a_methods_ablations_beside_other_methods_keep_its_colour_and_change_the_line():
    from platform.report.data import make_rows

    rows = make_rows([("cgthwm", "none"), ("cgthwm", "haptic"), ("tdmpc2", "none"), ("sac", "none")])
    assert [r.label for r in rows] == ["CG-THWM (ours), full method", "CG-THWM (ours), w/o haptics", "TD-MPC2", "SAC"]
    assert rows[0].colour == rows[1].colour != rows[2].colour
    assert [r.linestyle for r in rows] == ["-", "--", "-", "-"]


def test_an_export_redraws_the_same_figures_and_tables_without_the_store(fig6_store, tmp_path):
    """--export writes runs and metric histories into a folder; --from draws from it what MLflow gives."""
    uri, out, _ = fig6_store
    source = data.MlflowSource(uri)
    runs_path, metrics_path = source.export("fig6_ablations", tmp_path / "export")
    exported = data.ExportedSource(tmp_path / "export")
    assert exported.experiments() == ["fig6_ablations"]
    live, again = source.run_table("fig6_ablations"), exported.run_table("fig6_ablations")
    pd.testing.assert_frame_equal(live.drop(columns="params").sort_values("run_id").reset_index(drop=True),
                                  again.drop(columns="params").sort_values("run_id").reset_index(drop=True),
                                  check_dtype=False)
    redrawn = tmp_path / "figures"
    build.report(["fig6_ablations"], exported, redrawn, reps=500)
    for name in ("fig6_ablations.csv", "results.csv", "table1.md"):
        pd.testing.assert_frame_equal(pd.read_csv(out / name, sep="\t" if name.endswith(".md") else ","),
                                      pd.read_csv(redrawn / "fig6_ablations" / "paper" / name,
                                                  sep="\t" if name.endswith(".md") else ","))
    with pytest.raises(data.ReportError, match="no exported runs"):
        data.ExportedSource(tmp_path)


def test_a_run_without_the_params_the_curves_need_is_left_out_and_named(tmp_path):
    """A run logged by hand (or by an older version) without budget.eval_every: the report draws the
    others and says in one line which it left out and why."""
    uri = sqlite_uri(tmp_path / "mlflow.db")
    client = MlflowClient(uri)
    experiment = client.create_experiment("fig4_complex_peg_hole")
    for seed in range(2):
        log_run(client, experiment, tags("cgthwm", "none", seed), params(), curves(0, seed))
    bare = {k: v for k, v in params().items() if k != "budget.eval_every"}
    log_run(client, experiment, tags("cgthwm", "none", 2), bare, curves(0, 2))
    build.report(["fig4_complex_peg_hole"], data.MlflowSource(uri), tmp_path / "out", reps=200)
    out = tmp_path / "out" / "fig4_complex_peg_hole" / "paper"
    assert pd.read_csv(out / "fig4_complex_peg_hole.csv").groupby("label").n.max()["CG-THWM (ours)"] == 2
    assert "left out, not drawn: 1 finished without budget.eval_every" in (out / "results.md").read_text()



def test_metric_and_tier_pick_what_is_drawn(fig6_store, tmp_path):
    uri, _, _ = fig6_store
    build.report(["fig6_ablations"], data.MlflowSource(uri), tmp_path, reps=50, metric="eval/easy/success_once",
                 tier="hard")
    out = tmp_path / "fig6_ablations" / "paper"
    easy = pd.read_csv(out / "fig6_ablations_eval_easy_success_once.csv")
    full = easy[easy.label == "full method"].sort_values("step")
    np.testing.assert_allclose(full["mean"], np.mean([np.clip(known_success(0, s) + 0.1, 0, 1) for s in range(5)], axis=0))
    assert (out / "fig6_ablations_eval_easy_success_once.png").is_file()
    assert set(pd.read_csv(out / "fig6_ablations_tiers.csv").tier) == {"hard"}
    with pytest.raises(data.ReportError, match="--metric eval/nothing: no run of fig6_ablations"):
        build.report(["fig6_ablations"], data.MlflowSource(uri), tmp_path, reps=50, metric="eval/nothing")
