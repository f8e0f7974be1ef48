"""The report on small synthetic run folders: values read back, figures written, bad folders
reported by name and skipped."""
import json
import os

import numpy as np
import pytest

from critiq_retry import report

HEADER = ("iteration,wall_time_s,env_steps,teacher_queries,dataset_size,loss/imitation,"
          "eval/val_success,eval/val_exploration_level\n")


def make_run(root, name, success, queries=100, rows=3, csv=True):
    folder = root / name
    folder.mkdir()
    final = {"success_rate": success, "exploration_level": 2, "teacher_queries": queries,
             "train_wall_time_s": 120.0, "search_order": [1, 0, 2],
             "success_by_needed": {"episodes": [10, 50, 40], "successes": [0, 50, 20]},
             "episodes": 100, "successes_by_tried": [0, 30, 20, 10]}
    (folder / "final.json").write_text(json.dumps(final))
    if csv:
        lines = [f"{i},{10 * i},{100 * i},{queries},{queries},0.1,{success},{min(i, 2)}\n"
                 for i in range(rows)]
        (folder / "metrics.csv").write_text(HEADER + "".join(lines))
    return folder


def test_table_values_and_figures(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    for seed, s in enumerate([0.5, 0.7, 0.9]):
        make_run(sweep, f"drawer__critiq__{seed}", s)
        make_run(sweep, f"drawer__dagger__{seed}", 0.0, queries=1000)
    out = tmp_path / "report"
    assert report.main([str(sweep), "--out", str(out)]) == 0
    md = (out / "results.md").read_text()
    # mean 0.7, sd 0.2, t(2) = 4.303: half-width 4.303 * 0.2 / sqrt(3) = 0.50
    assert "| drawer | critiq | 3 | 0.70 ± 0.50 | 0.50, 0.70, 0.90 |" in md
    assert "| drawer | dagger | 3 | 0.00 ± 0.00 |" in md
    assert md.index("dagger") < md.index("critiq")  # the paper's method order
    # Successes at the last option; the first evaluation at validation >= 0.95 (only 0.9's run,
    # never, as its validation column stays at 0.9).
    row = next(l for l in md.splitlines() if l.startswith("| drawer | critiq |"))
    assert row.endswith("| 10/100, 10/100, 10/100 | never; never; never |")
    for f in ("success.png", "exploration_over_time.png", "learning_curves_time.png",
              "learning_curves_steps.png", "teacher_queries.png", "dataset_size.png",
              "aliasing_error.png", "success_by_needed.png"):
        assert (out / f).stat().st_size > 1000, f
    assert not (out / "head_start_curves_time.png").exists()  # only with a critiq+retry row


def test_a_head_starts_train_time_counts_its_first_stage(tmp_path):
    """critiq+retry's train wall time is its ReTRy stage's plus its CritiQ stage's (120 s each
    here: 4.0 min); without the stage's final.json it shows none rather than half of it."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    for seed in range(2):
        make_run(make_run(sweep, f"nav__critiq+retry__{seed}", 1.0), "critiq", 0.9)
    make_run(sweep, "push__critiq+retry__0", 1.0)
    runs = report.load_runs(str(sweep), lambda message: None)
    md, _ = report.table(runs)
    row = lambda t: next(l for l in md.splitlines() if l.startswith(f"| {t} | critiq+retry |"))
    assert row("nav").split(" | ")[7] == "4.0"
    assert row("push").split(" | ")[7] == "-"


def test_first_reach():
    m = {"eval/val_success": report.np.array([0.5, 0.96, 1.0]),
         "env_steps": report.np.array([1000.0, 460000.0, 480000.0]),
         "wall_time_s": report.np.array([10.0, 900.0, 960.0])}
    assert report.first_reach(m) == "460k steps, 15 min"
    assert report.first_reach(m, level=1.0) == "480k steps, 16 min"
    assert report.first_reach(None) == "-"
    m["eval/val_success"][:] = 0.2
    assert report.first_reach(m) == "never"


def test_ci95():
    assert report.ci95([1.0]) == (1.0, None)  # one seed: no interval
    assert report.show(*report.ci95([1.0])) == "1.00"
    mean, half = report.ci95([0.0, 1.0])
    assert mean == pytest.approx(0.5)
    assert half == pytest.approx(12.706 * 0.70710678 / 1.41421356, rel=1e-4)
    # Beyond the old 10-row table: the exact quantile, t(0.975, 29) = 2.0452, not z = 1.96.
    v = [0.0, 1.0] * 15
    _, half = report.ci95(v)
    sd = np.std(v, ddof=1)
    assert half == pytest.approx(2.04523 * sd / np.sqrt(30), rel=1e-4)


def test_bad_run_folders_are_reported_and_skipped(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    make_run(sweep, "push__bc__0", 0.3)
    bad_csv = make_run(sweep, "push__bc__1", 0.4)
    with open(bad_csv / "metrics.csv", "a") as f:
        f.write("3,30,300")  # truncated last line
    (sweep / "push__bc__2").mkdir()  # no final.json
    broken = sweep / "push__bc__3"
    broken.mkdir()
    (broken / "final.json").write_text('{"success_rate": 0.')  # truncated JSON
    out = tmp_path / "report"
    assert report.main([str(sweep), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "push__bc__1: metrics.csv unreadable" in err
    assert "push__bc__2: not finished (no final.json)" in err
    assert "push__bc__3: no usable final.json" in err
    md = (out / "results.md").read_text()
    assert "| push | bc | 2 | 0.35 ±" in md  # runs 0 and 1 count; 2 and 3 do not
    assert "skipped: push__bc__3" in md  # a broken file is listed; an unfinished run is not
    assert "push__bc__2" not in md


def test_no_usable_runs_is_an_error(tmp_path):
    (tmp_path / "x__y__0").mkdir()
    with pytest.raises(SystemExit):
        report.main([str(tmp_path)])


def test_robustness_table(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    for seed, (nominal, noisy) in enumerate([(0.8, 0.4), (0.6, 0.2)]):
        folder = make_run(sweep, f"drawer__critiq__{seed}", nominal)
        robust = folder / "robust" / "obs_noise_0.0025"
        robust.mkdir(parents=True)
        (robust / "final.json").write_text(json.dumps({"success_rate": noisy}))
    # One seed only under friction: the cell says so.
    friction = sweep / "drawer__critiq__0" / "robust" / "drawer_friction_4"
    friction.mkdir()
    (friction / "final.json").write_text(json.dumps({"success_rate": 0.5}))
    broken = sweep / "drawer__critiq__1" / "robust" / "drawer_damping_4"
    broken.mkdir()
    (broken / "final.json").write_text("{")
    out = tmp_path / "report"
    assert report.main([str(sweep), "--out", str(out)]) == 0
    md = (out / "results.md").read_text()
    assert "| method | seeds | nominal | drawer_friction_4 | obs_noise_0.0025 |" in md
    assert "| critiq | 2 | 0.70 | 0.50 (1 seeds) | 0.30 |" in md
    assert "robust/drawer_damping_4 unreadable" in md


def test_runs_a_check_names_are_reported_and_left_out(tmp_path, capsys):
    """Given a check (the experiment's report passes runs.damage with the policy reader), a run it
    names is left out of the table and named with why, one line each in the report and on stderr."""
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    for seed, s in enumerate([0.3, 0.5, 0.7]):
        make_run(sweep, f"push__bc__{seed}", s)
    why = {"push__bc__1": "policy.bin is missing", "push__bc__2": "final.json lacks task"}
    out = tmp_path / "report"
    assert report.main([str(sweep), "--out", str(out)], check=lambda f: why.get(os.path.basename(f))) == 0
    err = capsys.readouterr().err
    md = (out / "results.md").read_text()
    assert "| push | bc | 1 | 0.30 |" in md
    for name, problem in why.items():
        line = f"{name}: damaged ({problem}); not used (critiq-sweep sets it aside and runs it again)"
        assert line == report.not_used(name, problem)
        assert f"report: {line}\n" in err and f"- skipped: {line}" in md
    # The experiment's summary counts the same runs.
    e = {"tasks": ["push"], "methods": ["bc"], "seeds": [0, 1, 2], "paper": {}}
    check = lambda f: why.get(os.path.basename(f))
    assert "| push | bc | 1/3 | 0.30 | 0.30 | - |" in report.summary_table(e, str(sweep), check)
    assert "| push | bc | 3/3 |" in report.summary_table(e, str(sweep))
