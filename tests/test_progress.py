"""A job's progress: its rate over the recent past, not since it started (seeding runs faster than learning)."""
from platform import training_stats
from platform.training_stats import RATE_WINDOW_S, TrainingStats, clock


def test_the_eta_follows_the_recent_rate_not_the_warm_up(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(training_stats.time, "perf_counter", lambda: now[0])
    stats = TrainingStats(first_step=1, total_steps=10_000)
    now[0] = 60.0
    fast = stats.progress(2_000)  # seeding: no updates, 33 steps/s
    assert fast["steps_per_s"] == round(2_000 / 60, 2)
    for _ in range(20):  # then learning at 2 steps/s, for 10 minutes
        now[0] += 30
        step = 2_000 + int(2 * (now[0] - 60))
        slow = stats.progress(step)
    assert slow["steps_per_s"] == 2.0  # the window holds only the last RATE_WINDOW_S of it
    assert slow["eta_s"] == (10_000 - step) // 2
    assert now[0] - stats.marks[0][0] <= RATE_WINDOW_S + 30


def test_progress_is_due_every_so_often_and_an_unknown_eta_prints_as_a_question_mark(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(training_stats.time, "perf_counter", lambda: now[0])
    stats = TrainingStats(first_step=1, total_steps=100)
    assert not stats.progress_due(30)
    now[0] = 30.0
    assert stats.progress_due(30)
    assert stats.progress(0)["eta_s"] == "" and clock("") == "?"


def test_on_a_terminal_the_table_is_redrawn_in_place(tmp_path):
    import io

    from platform.progress import Job, Monitor, Row

    jobs = [Job([f"seed={s}"], "sac", "none", s, "push_cube", "smoke", "sqlite:///x.db", "e", f"k{s}", 300) for s in (0, 1)]
    out = io.StringIO()
    monitor = Monitor(jobs, stream=out, in_place=True)
    monitor.show([Row(job, None) for job in jobs])
    first = out.getvalue()
    assert first.splitlines()[1].split()[:7] == ["sac", "/", "none", "/", "seed", "0", "pending"]
    monitor.show([Row(job, None) for job in jobs])
    assert out.getvalue()[len(first):].startswith("\x1b[3F\x1b[J")  # up over the header and two rows, erase


def test_in_a_log_a_job_gets_a_line_only_when_it_changes():
    import io

    from platform.progress import Job, Monitor, Row

    job = Job(["seed=0"], "sac", "none", 0, "push_cube", "smoke", "sqlite:///x.db", "e", "k0", 300)
    out = io.StringIO()
    monitor = Monitor([job], stream=out)
    monitor.show([Row(job, None)])
    assert out.getvalue() == ""  # a job that has not started says nothing
