"""The statistics of the paper table over seeds (recipes/seed_statistics.py), and the table itself
(recipes/sweep.py paper_table, benchmarks/figures.py PaperTable) on hand-made run folders."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from rliable import metrics as rly_metrics

from recipes import seed_statistics as stats
from recipes import sweep
from recipes.seed_statistics import RatioEstimate


# --------------------------------------------------------------------------- censored quantiles
def test_a_seed_that_never_got_there_counts_at_its_budget_and_flags_the_quantiles_it_moves():
    # cycles to 0.9 of three seeds, the third never got there in its 80 cycles
    quantiles, flagged = stats.censored_quantiles([30, 40, 80], [False, False, True])
    assert quantiles.tolist() == [35.0, 40.0, 60.0]  # numpy's linear quartiles, the budget in place
    assert flagged.tolist() == [False, False, True]  # the median is exact, the upper quartile a lower bound
    # two of three censored: the median is the budget, a lower bound ("> 80"), and so is the lower
    # quartile, which lies between the hit and a budget
    quantiles, flagged = stats.censored_quantiles([30, 80, 80], [False, True, True])
    assert quantiles.tolist() == [55.0, 80.0, 80.0] and flagged.tolist() == [True, True, True]
    # half of an even count censored: the median lies between the last hit and the budget, a lower bound
    quantiles, flagged = stats.censored_quantiles([10, 20, 80, 80], [False, False, True, True])
    assert quantiles.tolist() == [17.5, 50.0, 80.0] and flagged.tolist() == [False, True, True]
    # a seed censored at a smaller budget than another seed's hit: the median rests on it
    assert stats.censored_quantiles([50, 60, 70], [True, False, False], [50])[1].tolist() == [True]
    assert stats.censored_quantiles([50, 60, 70], [False, False, False], [50])[1].tolist() == [False]


def test_censored_quantiles_run_along_an_axis_and_refuse_nan():
    values = np.array([[30, 40, 80], [30, 80, 80]])
    censored = values == 80
    quantiles, flagged = stats.censored_quantiles(values, censored, [50])
    assert quantiles.tolist() == [[40.0, 80.0]] and flagged.tolist() == [[False, True]]
    with pytest.raises(ValueError, match="NaN"):
        stats.censored_quantiles([30, np.nan], [False, True])


def test_the_censored_median_is_infinite_where_it_rests_on_a_seed_that_never_got_there():
    # what recipes/sweep.py's table prints as "not reached": the median of censored_quantiles, inf where flagged
    assert stats.censored_median([30, 40, 80], [False, False, True]) == 40.0
    assert stats.censored_median([10, 20, 30, 40], [False] * 4) == 25.0
    assert stats.censored_median([30, 80, 80], [False, True, True]) == np.inf
    assert stats.censored_median([10, 20, 80, 80], [False, False, True, True]) == np.inf  # half of an even count
    assert stats.censored_median([50, 60, 70], [True, False, False]) == np.inf  # a budget short of a hit
    with pytest.raises(ValueError, match="NaN"):
        stats.censored_median([30, np.nan], [False, False])


# --------------------------------------------------------------------------- the ratio and its interval
def _lognormal_steps(rng, median, seeds):
    return np.exp(rng.normal(np.log(median), 0.3, seeds))


def test_the_ratios_interval_covers_the_true_ratio_and_narrows_with_more_seeds():
    # HER's median 200k env steps, HERDT's 100k: the true ratio of medians is 2
    rng = np.random.default_rng(1)
    covered, widths = {}, {}
    for seeds in (10, 40):
        estimates = [
            stats.ratio_of_medians(
                _lognormal_steps(rng, 200e3, seeds), _lognormal_steps(rng, 100e3, seeds), reps=1000, seed=k
            )
            for k in range(200)
        ]
        covered[seeds] = np.mean([e.low <= 2.0 <= e.high for e in estimates])
        widths[seeds] = np.mean([e.high - e.low for e in estimates])
        assert all(e.bound == "exact" for e in estimates)
    assert covered[10] >= 0.9 and covered[40] >= 0.9  # a 95% interval, on 200 data sets each
    assert widths[40] < 0.7 * widths[10]  # four times the seeds: about half the width


def test_the_ratio_is_reproducible_and_a_censored_median_makes_it_a_bound():
    her, herdt = [180_000.0, 110_000.0, 187_500.0], [85_000.0, 77_500.0, 110_000.0]
    estimate = stats.ratio_of_medians(her, herdt, seed=3)
    assert estimate == stats.ratio_of_medians(her, herdt, seed=3)
    assert estimate.ratio == pytest.approx(180_000 / 85_000) and estimate.low <= estimate.ratio <= estimate.high
    assert str(estimate).startswith("2.12 [")
    never = [210_000.0] * 3  # HER's budget: no seed reached the level
    lower = stats.ratio_of_medians(never, herdt, numerator_censored=[True] * 3)
    assert (
        lower.bound == "lower" and lower.ratio == pytest.approx(210_000 / 85_000) and str(lower).startswith("≥ 2.47 [")
    )
    upper = stats.ratio_of_medians(herdt, never, denominator_censored=[True] * 3)
    assert upper.bound == "upper" and str(upper).startswith("≤ 0.40 [")
    both = stats.ratio_of_medians(never, never, numerator_censored=[True] * 3, denominator_censored=[True] * 3)
    assert both.bound == "none" and str(both) == "-"
    with pytest.raises(ValueError, match="numerator_censored"):
        stats.ratio_of_medians(her, herdt, numerator_censored=[True])


# --------------------------------------------------------------------------- the verdict of a claim
@pytest.mark.parametrize(
    "estimate, direction, expected",
    [
        (RatioEstimate(2.1, 1.6, 3.0, "exact"), 1, "reproduced"),
        (RatioEstimate(2.1, 1.6, 3.0, "lower"), 1, "reproduced"),  # at least 2.1: the more so
        (RatioEstimate(1.2, 0.8, 1.6, "exact"), 1, "not reproduced"),
        (RatioEstimate(0.5, 0.3, 0.7, "exact"), 1, "reversed"),
        (RatioEstimate(0.5, 0.3, 0.7, "lower"), 1, "not reproduced"),  # at least 0.5: may well be above 1
        (RatioEstimate(1.5, 1.2, 1.9, "upper"), 1, "not reproduced"),  # at most 1.5: may well be below 1
        (RatioEstimate(0.5, 0.3, 0.7, "upper"), 1, "reversed"),
        (RatioEstimate(0.5, 0.3, 0.7, "exact"), -1, "reproduced"),  # a claim that the ratio is below 1
        (RatioEstimate(2.1, 1.6, 3.0, "exact"), -1, "reversed"),
        (RatioEstimate(1.1, 0.8, 1.5, "exact"), 0, "reproduced"),  # a claim of no effect
        (RatioEstimate(2.1, 1.6, 3.0, "exact"), 0, "not reproduced"),
        (RatioEstimate(1.1, 0.8, 1.5, "lower"), 0, "not reproduced"),  # a bound cannot show there is none
        (RatioEstimate(1.0, 1.0, 1.0, "none"), 1, "not reached"),
    ],
)
def test_the_verdict_reads_the_interval_on_the_papers_side_of_one(estimate, direction, expected):
    assert stats.verdict(estimate, direction=direction) == expected


def test_the_verdict_refuses_an_unknown_direction():
    with pytest.raises(ValueError, match="direction"):
        stats.verdict(RatioEstimate(2.0, 1.5, 2.5, "exact"), direction=2)


# --------------------------------------------------------------------------- IQM and probability of improvement
def test_the_iqm_is_the_mean_of_the_middle_half():
    scores = np.array([0.9, 0.0, 0.3, 1.0, 0.2, 0.5, 0.1, 0.4])
    # sorted 0.0 0.1 | 0.2 0.3 0.4 0.5 | 0.9 1.0: two cut at each end
    assert float(stats.iqm(scores)) == pytest.approx((0.2 + 0.3 + 0.4 + 0.5) / 4)
    assert float(stats.iqm(scores)) == pytest.approx(rly_metrics.aggregate_iqm(scores))
    # per point: the seeds of each column on their own
    curve = np.stack([scores, 2 * scores], 1)
    assert stats.iqm(curve).tolist() == pytest.approx([0.35, 0.7])


def test_the_iqm_interval_holds_its_point_is_seeded_and_leaves_numpys_global_stream_alone():
    rng = np.random.default_rng(0)
    scores = rng.uniform(size=(8, 1, 3))  # [seeds, tasks, points]
    np.random.seed(123)
    expected_next = np.random.random_sample()
    np.random.seed(123)
    point, low, high = stats.iqm_interval(scores, reps=300, seed=5)
    assert np.random.random_sample() == expected_next  # the caller's stream goes on where it was
    assert point.tolist() == pytest.approx(stats.iqm(scores[:, 0]).tolist())
    assert (low <= point).all() and (point <= high).all() and (low < high).all()
    again = stats.iqm_interval(scores, reps=300, seed=5)
    assert all(np.array_equal(a, b) for a, b in zip((point, low, high), again))
    # every seed alike: nothing to resample, the interval is the value
    assert [float(v) for v in stats.iqm_interval(np.full((5, 1), 0.8), reps=50)] == pytest.approx([0.8, 0.8, 0.8])
    with pytest.raises(ValueError, match="NaN"):
        stats.iqm_interval(np.array([[0.5], [np.nan]]), reps=10)


def test_probability_of_improvement_is_one_for_dominated_one_half_for_identical_zero_for_reversed_runs():
    better, worse = np.array([[0.9], [0.8], [0.95]]), np.array([[0.1], [0.3]])
    assert stats.probability_of_improvement(better, worse, reps=200) == (1.0, 1.0, 1.0)
    assert stats.probability_of_improvement(worse, better, reps=200) == (0.0, 0.0, 0.0)
    p, low, high = stats.probability_of_improvement(better, better.copy(), reps=200)
    assert p == 0.5 and low <= 0.5 <= high
    overlapping = stats.probability_of_improvement(np.array([[0.5], [0.7]]), np.array([[0.6], [0.4]]), reps=200)
    assert overlapping[0] == 0.75 and overlapping[1] < overlapping[0] < overlapping[2]


# --------------------------------------------------------------------------- the table on run folders
CYCLES = 20


def _run(root, name, *, algo, seed, curve, herdt=None, retest=None, task="FetchPush"):
    """A run folder as recipes/sweep.py --publish leaves it: metrics.csv, config.yaml (and retest.csv)."""
    out = root / name
    out.mkdir(parents=True)
    lines = ["cycle,env_steps,success_rate"] + [f"{c},{2500 * c},{s}" for c, s in enumerate(curve, 1)]
    (out / "metrics.csv").write_text("\n".join(lines) + "\n")
    config = {
        "task": task,
        "algo": algo,
        "seed": seed,
        "goal_distribution": "interval",
        "num_envs": 1,
        "test_rollouts": 20,
    }
    if algo == "herdt":
        config["herdt"] = {"n_recursive": 1, "feedback": True, **(herdt or {})}
    (out / "config.yaml").write_text(yaml.safe_dump(config))
    if retest:
        rows = ["cycle,env_steps,rollouts,success_rate,seed"] + [f"{c},{2500 * c},100,{s},0" for c, s in retest.items()]
        (out / "retest.csv").write_text("\n".join(rows) + "\n")


def _curve(first_at: dict[float, int]) -> list[float]:
    """Test success that first reaches each level at the given cycle (and stays there)."""
    return [max([0.0] + [level for level, cycle in first_at.items() if c >= cycle]) for c in range(1, CYCLES + 1)]


def _fake_push(root):
    # HER: 0.5 at cycles 6-9, never 0.8 or 0.9 in 20 cycles; HERDT: 0.5 at 3-4, 0.9 at 5-6; no feedback: 0.9 at 7-8
    for seed, at in enumerate([6, 7, 8, 9]):
        _run(
            root / "a",
            f"her-{seed}",
            algo="her",
            seed=seed,
            curve=_curve({0.5: at}),
            retest={at: 0.55} if seed == 0 else None,
        )  # one retested run: the others enter with their tests
    for seed, (half, top) in enumerate([(3, 5), (3, 5), (4, 6), (4, 6)]):
        _run(root / "b", f"herdt-{seed}", algo="herdt", seed=seed, curve=_curve({0.5: half, 0.9: top}))
    for seed, top in enumerate([7, 8]):
        _run(
            root / "b",
            f"nofeedback-{seed}",
            algo="herdt",
            seed=seed,
            curve=_curve({0.5: 4, 0.9: top}),
            herdt={"feedback": False},
        )


def _rows(table: str, first_cell: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip("|").split("|")]
        for line in table.splitlines()
        if line.startswith(f"| {first_cell}")
    ]


def test_the_paper_table_reports_censored_levels_ratios_verdicts_and_the_iqm(tmp_path):
    _fake_push(tmp_path)
    table = sweep.paper_table(
        [tmp_path / "a", tmp_path / "b"], out=tmp_path / "out", success=sweep.RETEST_COLUMN, reps=200, notes=["a note"]
    )
    assert (tmp_path / "out" / "paper_table.md").read_text() == table and (
        tmp_path / "out" / "paper_table.png"
    ).is_file()
    assert "a note" in table and "## FetchPush (interval)" in table
    her, _ = _rows(table, "her-single")  # the arm's row, then its IQM row
    herdt, _ = _rows(table, "herdt-single")
    # seeds, test episodes, final success, cycles to 0.5 / 0.8 / 0.9, env steps to 0.5 / 0.8 / 0.9, the paper's cycles
    assert her[1:3] == ["4 (0-3)", "20; retests on 1 of 4"]
    assert her[3] == "0.50 [0.50, 0.50]"  # the last 10 cycles at 0.5 on every seed
    assert her[4] == "7.5 [6.75, 8.25]" and her[5:7] == ["> 20 [> 20, > 20]"] * 2  # censored at the 20 cycles run
    assert her[9] == "> 50000 [> 50000, > 50000]" and her[10] == "65"
    assert herdt[3] == "0.90 [0.90, 0.90]" and herdt[4] == "3.5 [3, 4]" and herdt[6] == "5.5 [5, 6]"
    assert herdt[9] == "13750 [12500, 15000]" and herdt[10] == "35"
    (claim,) = _rows(table, "HER / HERDT")
    # HER's 0.9 censored at its 50,000 env steps: at least 50,000 / 13,750, the interval well above 1
    assert claim[1] == "4 / 4" and claim[2].startswith("2.14 [") and claim[4].startswith("≥ 3.64 [")
    assert claim[5] == "HER 65 / HERDT 35 cycles = 1.86"
    assert claim[6] == "1.00 [1.00, 1.00]"  # every HERDT seed ends above every HER seed
    assert claim[7] == "reproduced (at 0.9)"
    (ablation,) = _rows(table, "feedback=False / HERDT")
    assert ablation[1] == "2 / 4" and ablation[5].startswith("Fig. 8") and ablation[7].endswith("(at 0.9)")
    assert _rows(table, "variant, IQM")[0][1:] == [
        "cycles 1-5",
        "cycles 6-10",
        "cycles 11-15",
        "cycles 16-20",
        "last 10 cycles",
    ]
    _, iqm = _rows(table, "herdt-single")  # the arm's row, then its IQM row
    # cycles 1-5: two seeds at mean 0.38 (0.5 from cycle 3, 0.9 from 5), two at 0.2 (0.5 from 4); the middle two
    assert iqm[1].startswith("0.29 [") and iqm[-1] == "0.90 [0.90, 0.90]"


def test_the_paper_table_cuts_a_panel_to_its_shortest_run_and_names_missing_arms(tmp_path):
    _fake_push(tmp_path)
    _run(tmp_path / "b", "herdt-4", algo="herdt", seed=4, curve=_curve({0.5: 3, 0.9: 5})[:8])  # a run under way
    table = sweep.paper_table(
        [tmp_path / "a", tmp_path / "b"], out=tmp_path, arms=["herdt-single", "her-single"], reps=50
    )
    assert "Every run cut to 8 cycles" in table
    assert [r[0] for r in _rows(table, "her")] == ["herdt-single", "her-single", "herdt-single", "her-single"]
    assert _rows(table, "her-single")[0][5] == "> 8 [> 8, > 8]"
    with pytest.raises(ValueError, match="herdt,n_recursive=2-single"):
        sweep.paper_table(tmp_path / "a", arms=["her-single", "herdt,n_recursive=2-single"], reps=50)
    with pytest.raises(ValueError, match="verdict_levels"):
        sweep.paper_table(tmp_path / "a", levels=(0.5, 0.8), reps=50)  # the default verdict reads 0.9


def test_the_sweep_command_writes_the_paper_table(tmp_path, capsys):
    for seed in (0, 1):
        _run(tmp_path, f"her-{seed}", algo="her", seed=seed, curve=_curve({0.5: 6 + seed}))
        _run(tmp_path, f"herdt-{seed}", algo="herdt", seed=seed, curve=_curve({0.5: 3, 0.9: 5 + seed}))
    sweep.main(["--root", str(tmp_path), "--paper-table", "--name", "paper"])
    printed = capsys.readouterr().out
    assert (tmp_path / "paper.md").read_text() == printed.rstrip("\n") + "\n"
    assert "env steps to 0.5, A / B [CI]" in printed and "env steps to 0.9, A / B [CI]" in printed  # --levels' default
    assert _rows(printed, "HER / HERDT")[0][-1] == "reproduced (at 0.9)"


def _benchmark_figures():
    spec = importlib.util.spec_from_file_location(
        "benchmark_figures", Path(__file__).parents[2] / "benchmarks" / "figures.py"
    )
    figures = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = figures  # its dataclass looks its module up there
    spec.loader.exec_module(figures)
    return figures


def test_the_figures_entry_leaves_out_a_root_not_published_yet_and_says_so(tmp_path, monkeypatch):
    _fake_push(tmp_path / "learning")
    figures = _benchmark_figures()
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: None)
    entry = figures.PaperTable(
        ("a", "b", "rerun"), "a test", arms=("her-single", "herdt-single"), success="success_rate"
    )
    table = entry.draw("paper", learning=tmp_path / "learning", out=tmp_path / "figures")
    assert "Not published yet (left out): `benchmarks/learning/rerun`." in table
    assert _rows(table, "HER / HERDT")[0][1] == "4 / 4"
