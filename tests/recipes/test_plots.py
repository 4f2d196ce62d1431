import numpy as np

from recipes.plots import seed_band

nan = np.nan


def test_a_seed_band_draws_only_the_cycles_every_seed_tested():
    # seed 0 tests every cycle, seed 1 every 2nd: a mean over whoever tested would zigzag
    # between seed 0 alone (0.1) and the two together (0.5)
    x = np.array([1.0, 2.0, 3.0, 4.0])
    data = np.array([[0.1, 0.1, 0.1, 0.1], [nan, 0.9, nan, 0.9]])
    points, mean, low, high = seed_band(x, data)
    np.testing.assert_array_equal(points, [2.0, 4.0])
    np.testing.assert_allclose(mean, [0.5, 0.5])
    np.testing.assert_allclose(low, [0.3, 0.3])
    np.testing.assert_allclose(high, [0.7, 0.7])


def test_a_seed_band_of_seeds_sharing_no_tested_cycle_averages_whoever_tested():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    data = np.array([[0.2, nan, nan, nan], [nan, nan, 0.6, nan]])
    points, mean, _, _ = seed_band(x, data)
    np.testing.assert_array_equal(points, [1.0, 3.0])  # the untested cycles 2 and 4 are left out
    np.testing.assert_allclose(mean, [0.2, 0.6])


# --------------------------------------------------------------------------- the warm-up's figure
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from recipes import plots  # noqa: E402
from recipes.curriculum_history import CurriculumHistory  # noqa: E402


def _drawn_points(ax):
    """(x, y) of every marker the axes show: marked lines and scatters, visible ones only."""
    points = []
    for line in ax.get_lines():
        if line.get_visible() and line.get_marker() not in (None, "None", "", " "):
            points += list(zip(line.get_xdata(), line.get_ydata()))
    for collection in ax.collections:
        if collection.get_visible():
            points += [tuple(p) for p in collection.get_offsets()]
    return points


def test_a_warm_up_that_stopped_at_generation_0_still_shows_its_tracks_and_says_so():
    # the quick start: every tree reached its target in the initial population, history [25, 1]
    fig = plots.warmup_convergence_figure(
        torch.full((25, 1), -4.0),
        reached=torch.ones(25, dtype=torch.bool),
        stopped_at=torch.zeros(25, dtype=torch.long),
    )
    ax = fig.axes[0]
    points = _drawn_points(ax)
    assert points and all(x == 0 and y == -4.0 for x, y in points)
    title = " ".join(ax.get_title().split())
    assert title == "Warm-up: best fitness per track; 25 tracks stopped at generation 0 (all reached their targets)"
    # an axis around the one value, not matplotlib's -0.04..0.04 for a single point
    low, high = ax.get_ylim()
    assert low < -4.0 < high and high - low >= 0.5
    assert list(ax.get_xticks()) == [0]
    plt.close(fig)


def test_the_warm_up_figure_marks_where_each_track_stopped():
    history = torch.tensor([[-5.0, -3.0, -1.0, -1.0], [-6.0, -6.0, -6.0, -6.0]])
    fig = plots.warmup_convergence_figure(
        history, reached=torch.tensor([True, False]), stopped_at=torch.tensor([2, -1])
    )
    ax = fig.axes[0]
    stars = [c for c in ax.collections if c.get_label() == "track stopped (early stop)"]
    assert [tuple(p) for p in stars[0].get_offsets()] == [(2.0, -1.0)]  # the track that never stopped has none
    title = " ".join(ax.get_title().split())
    assert "1 of 2 tracks stopped at generation 2, 1 ran all 3 generations" in title and "1 of 2 reached" in title
    plt.close(fig)


def test_the_warm_up_figure_is_drawn_from_the_runs_warmup_file(tmp_path, monkeypatch):
    # warmup.pt as recipes/train.py's run_warmup saves it (a run that predates stopped_at: no stop marks)
    torch.save({"history": torch.zeros(3, 1), "reached": torch.tensor([True, True, False])}, tmp_path / "warmup.pt")
    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    plots.plot_warmup_convergence(tmp_path / "warmup.pt", tmp_path / "warmup_convergence.png")
    assert (tmp_path / "warmup_convergence.png").stat().st_size > 0
    title = " ".join(figures[0].axes[0].get_title().split())
    assert (
        title
        == "Warm-up: best fitness per track; 3 tracks, 0 generations after the initial population (2 of 3 reached their targets)"
    )
    assert _drawn_points(figures[0].axes[0])


# --------------------------------------------------------------------------- the curriculum's colour bar
@pytest.mark.parametrize("cycles", [2, 3, 7])
def test_the_curriculum_colour_bar_ticks_whole_cycles(cycles):
    cycle = np.arange(1, cycles + 1)
    goal = np.stack([cycle / cycles, np.zeros(cycles)], 1)
    history = CurriculumHistory(
        cycle=cycle,
        track=np.zeros(cycles, dtype=int),
        goal=goal,
        point=goal,
        q=np.zeros(cycles),
        factor=np.ones(cycles),
        handover=np.zeros(cycles, dtype=bool),
        starts=np.zeros((1, 2)),
        targets=np.ones((1, 2)),
    )
    fig = plots.curriculum_figure(history)
    (colour_bar,) = [ax for ax in fig.axes if ax.get_ylabel() == "cycle"]
    low, high = colour_bar.get_ylim()
    ticks = [t for t in colour_bar.get_yticks() if low - 1e-9 <= t <= high + 1e-9]
    assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks)
    plt.close(fig)
