"""IQM and its stratified-bootstrap interval over seeds (issue 23, item 3): equal to rliable's own call; the curves
over seeds drawn from them."""

import csv
import json
import pathlib
import warnings

import numpy as np
import pytest
from rliable import library, metrics

from sb3_vgcrl.zoo.aggregate import BOOTSTRAP_REPS, iqm_curve_interval, iqm_interval, mean_std
from sb3_vgcrl.zoo.plots import plot_metric_curves


def rliable_iqm(scores, seed):
    """rliable's documented call (its README): scores (runs, tasks), IQM over all of them."""
    np.random.seed(seed)  # rliable 1.2 resamples from NumPy's global generator
    points, intervals = library.get_interval_estimates(
        {"x": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]), reps=BOOTSTRAP_REPS,
        random_state=np.random.RandomState(seed))
    return points["x"], intervals["x"]


def test_iqm_interval_equals_rliable_and_is_the_same_each_time():
    values = np.array([0.3, 2.1, 2.4, 2.5, 2.6, 2.9, 3.0, 9.0])
    point, interval = rliable_iqm(values[:, None], seed=0)
    np.random.seed(123)
    outside = np.random.get_state()[1].copy()
    result = iqm_interval(values)
    np.testing.assert_array_equal(np.random.get_state()[1], outside), "the caller's NumPy generator is left as it was"
    assert result == pytest.approx((point[0], interval[0, 0], interval[1, 0]), abs=0.0)
    assert iqm_interval(values) == result
    assert result[0] == pytest.approx(np.mean(np.sort(values)[2:6])), "the IQM drops a quarter at each end"
    assert result[1] < result[0] < result[2]


def test_iqm_curve_interval_per_step_equals_rliables_iqm():
    values = np.random.default_rng(0).normal(size=(5, 7))
    iqm, interval = iqm_curve_interval(values)
    assert iqm.shape == (7,) and interval.shape == (2, 7)
    np.testing.assert_allclose(iqm, [metrics.aggregate_iqm(values[:, step]) for step in range(7)])
    assert np.all(interval[0] <= iqm) and np.all(iqm <= interval[1])


def test_few_or_missing_runs():
    assert np.isnan(iqm_interval(np.array([np.nan]))).all()
    iqm, low, high = iqm_interval(np.array([1.5, np.nan]))
    assert iqm == 1.5 and np.isnan(low) and np.isnan(high), "one finite run: no interval"
    assert mean_std(np.array([1.0, 3.0, np.nan])) == (2.0, 1.0)
    mean, std = mean_std(np.array([4.0]))
    assert mean == 4.0 and np.isnan(std)


@pytest.mark.parametrize("aggregate", ["mean", "iqm"])
def test_curves_with_a_step_no_run_evaluated_draw_it_as_a_gap_without_warnings(tmp_path, aggregate):
    # as the seeds grid's SN trials: LGR(z) redone at the last evaluation only, NaN before it in every seed
    runs = []
    for seed in range(3):
        run = tmp_path / f"s{seed}"
        run.mkdir()
        np.savez(run / "evaluations.npz", timesteps=np.array([10, 20, 30]), F=np.array([0.1, 0.5, 1.0]) + seed,
                 LGR_z=np.array([np.nan, np.nan, 0.06 + 0.01 * seed]))
        runs.append(run)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = plot_metric_curves({"sn": runs}, tmp_path / "curves.png", ("F", "LGR_z"), aggregate=aggregate)
    assert out.stat().st_size > 5000


def test_curves_say_which_runs_they_leave_out_and_why(tmp_path, capsys):
    good, empty, other = tmp_path / "good", tmp_path / "empty", tmp_path / "other"
    for run in (good, empty, other):
        run.mkdir()
    np.savez(good / "evaluations.npz", timesteps=np.array([10, 20]), F=np.array([0.1, 0.2]))
    np.savez(empty / "evaluations.npz", timesteps=np.array([], dtype=int), F=np.array([]))
    np.savez(other / "evaluations.npz", timesteps=np.array([10]), LGR_z=np.array([0.3]))
    plot_metric_curves({"runs": [good, empty, other]}, tmp_path / "curves.png", ("F",))
    err = capsys.readouterr().err.splitlines()
    assert err == [f"plot curves: F of 'runs' leaves out {empty}: its evaluations.npz holds no evaluation yet",
                   f"plot curves: F of 'runs' leaves out {other}: no 'F' in its evaluations.npz"]


def test_a_learning_curve_without_evaluations_says_so_in_its_panel(tmp_path, monkeypatch):
    import pandas as pd

    from sb3_vgcrl.zoo import plots

    run = tmp_path / "run"
    run.mkdir()
    with open(run / "0.monitor.csv", "w") as file:
        file.write('#{"t_start": 0, "env_id": "x"}\n')
        pd.DataFrame({"r": [1.0, 2.0], "l": [100, 100], "t": [1.0, 2.0]}).to_csv(file, index=False)
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, out: figures.append(fig) or pathlib.Path(out))
    plots.plot_learning_curve([run], tmp_path / "curve.png")
    (fig,) = figures
    panel = fig.axes[1]
    assert [t.get_text() for t in panel.texts] == ["no evaluations"] and not panel.get_xticks().size


def test_table_tells_cells_apart_by_what_q_reads_and_draws_the_references(tmp_path, monkeypatch):
    """The Ant pilots (published) share |G|, variant and env; q's input makes their cells, and each cell's
    curves carry the paper's value and the zero-action score as lines."""
    from sb3_vgcrl.experiments import table
    from sb3_vgcrl.zoo import plots

    pilots = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "ant_pilot"
    runs = [str(pilots / name) for name in ("Ant-v4_G2_vel_r4_s0", "Ant-v4_G2_vel_r8_s0", "Ant-v4_G2_pos_r4_s0")]
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, out: figures.append((fig, pathlib.Path(out))) or pathlib.Path(out))
    assert table.table([*runs, "-o", str(tmp_path / "t"), "--curves", "--no-random-actions"]) == 0
    table5, _ = (tmp_path / "t.md").read_text().split("\nCoverage")  # the Ant's torso coverage table below
    rows = {line.split(" | ")[3]: line for line in table5.strip().splitlines()[2:]}
    coverage = [out for _, out in figures if out.name.endswith("_coverage.png")]
    assert [out.name for out in coverage] == ["t_Ant-v4_coverage.png"]
    figures = [(fig, out) for fig, out in figures if out not in coverage]
    assert sorted(rows) == ["info[x_position, y_position]", "observation[13, 14]"]
    assert " | 2 | 200000 | " in rows["observation[13, 14]"] and " | 1 | 200000 | " in rows["info[x_position, y_position]"]
    assert sorted(out.name for _, out in figures) == ["t_Ant-v4_G2_learned+pher+sn_info-x-position--y-position.png",
                                                      "t_Ant-v4_G2_learned+pher+sn_observation-13--14.png"]
    with open(tmp_path / "t.csv") as file:
        csv_rows = {row["q_reads"]: row for row in csv.DictReader(file)}
    for fig, out in figures:
        goal = "observation[13, 14]" if "observation" in out.name else "info[x_position, y_position]"
        f_panel, lgr_panel = fig.axes
        lines = {line.get_label(): line.get_ydata()[0] for ax in (f_panel, lgr_panel) for line in ax.get_lines()
                 if line.get_label().startswith("paper")}
        assert lines == {"paper (1M steps): 2.352": 2.352, "paper (1M steps): 0.023": 0.023}
        assert [t.get_text() for t in f_panel.get_legend().get_texts()][-1] == "paper (1M steps): 2.352"
        # the zero-action score moves with q: a curve, each evaluation's mean over the cell's runs
        (zero,) = [line for line in lgr_panel.get_lines() if line.get_label() == "zero-action (each evaluation)"]
        members = [run for run in runs if ("_pos_" in pathlib.Path(run).name) == ("info" in goal)]
        expected = np.mean([np.load(pathlib.Path(run) / "vgcrl_sac" / "Ant-v4_1" / "evaluations.npz")["LGR_z_zero"]
                            for run in members], axis=0)
        assert zero.get_xdata()[-1] == 200_000 and np.allclose(zero.get_ydata(), expected)
        assert zero.get_ydata()[-1] == pytest.approx(float(csv_rows[goal]["LGR_z_zero"]))
        assert np.ptp(zero.get_ydata()) > 0.05  # not a constant: why it is a curve


def test_table_lists_coverage_distance_and_goal_reaching_beside_random_actions(tmp_path, monkeypatch):
    """Published maze runs, VGCRL's and METRA's: a METRA run is its own variant, each cell's coverage and distance
    are its runs' last evaluations, and random actions on the same maze match maze_coverage.py's published ones."""
    from sb3_vgcrl.experiments import table
    from sb3_vgcrl.zoo import plots

    grid = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "maze_objectives"
    runs = [grid / name for name in ("PointMaze_Medium-v3_preset_s1", "PointMaze_Medium-v3_metra_s0",
                                     "PointMaze_Medium-v3_metra_s1", "PointMaze_Medium-v3_metra_norm_s0")]
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, out: figures.append((fig, pathlib.Path(out))) or pathlib.Path(out))
    assert table.table([*map(str, runs), "-o", str(tmp_path / "t"), "--curves"]) == 0
    with open(tmp_path / "t_coverage.csv") as file:
        rows = {row["variant"]: row for row in csv.DictReader(file)}
    assert sorted(rows) == ["learned+pher+sn", "metra", "metra_norm"]
    assert [rows[v]["n_runs"] for v in ("learned+pher+sn", "metra", "metra_norm")] == ["1", "2", "1"]
    last = {run.name: np.load(run / "vgcrl_sac" / "PointMaze_Medium-v3_1" / "evaluations.npz") for run in runs}
    metra = [last[f"PointMaze_Medium-v3_metra_s{seed}"] for seed in (0, 1)]
    assert float(rows["metra"]["coverage_mean"]) == pytest.approx(np.mean([e["coverage"][-1] for e in metra]))
    assert float(rows["metra"]["distance_mean"]) == pytest.approx(np.mean([e["distance"][-1] for e in metra]))
    published = json.loads((grid / "maze_coverage.json").read_text())["results"][0]
    for row in rows.values():  # the same maze, episodes (32) and seed (0) as the benchmark's random actions
        assert float(row["coverage_random"]) == published["coverage_random"]
        assert float(row["distance_random"]) == pytest.approx(published["distance_random"], abs=5e-4)
        assert float(row["goal_distance_random"]) == pytest.approx(published["goal_distance_random"], abs=5e-4)
    assert "| 2 | metra | PointMaze_Medium-v3 | observation | 2 | 100000 |" in (tmp_path / "t.md").read_text()
    ((fig, out),) = [(fig, out) for fig, out in figures if out.name.endswith("_coverage.png")]
    assert out.name == "t_PointMaze_Medium-v3_coverage.png"
    cells = fig.axes[0]
    (random,) = [line for line in cells.get_lines() if line.get_label().startswith("random actions")]
    assert random.get_ydata()[0] == published["coverage_random"]
    assert sum(line.get_label().startswith("|G|=2 metra (") for line in cells.get_lines()) == 1
