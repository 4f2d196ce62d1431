"""The paper's table at the paper's scale: per task, each arm's cycles and env steps to each
success level over seeds (median and inter-quartile range, censored runs kept), its final
success, the paper's claims (HER / HERDT, the ablations / HERDT) as ratios with bootstrap
intervals and a verdict, the probability that HERDT improves on HER and the interquartile mean
of success (Agarwal et al. 2021, through :mod:`recipes.seed_statistics`), and the Fig. 6
analogue (mean line and inter-quartile band over seeds).

``python recipes/sweep.py --root ROOT [ROOT ...] --paper-table --out DIR`` writes it;
``python benchmarks/figures.py paper_table`` draws it from the committed runs.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

import numpy as np

from recipes import plots, seed_statistics
from recipes.config import Config, config_dict
from recipes.run_folder import RETEST_COLUMN, read_metrics
from recipes.run_index import (
    METRIC_LABELS,
    PAPER_CYCLES,
    algo_name,
    as_roots,
    check_levels,
    out_folder,
    panel_name,
    protocol_name,
    run_settings,
    select_runs,
)

#: The test-success levels the paper table reports, and those its verdict reads a claim at: the
#: first of them that either arm's median reaches.
PAPER_TABLE_LEVELS = (0.5, 0.8, 0.9)
VERDICT_LEVELS = (0.9, 0.5)
#: The paper's ablation claims (Sect. 4.2), by the curriculum setting a HERDT variant changes:
#: ``(direction, what the paper says)`` per task (``None``: every other task), the direction
#: being that of ``variant / HERDT`` in env steps (:func:`recipes.seed_statistics.verdict`;
#: ``None``: the paper gives none to test).
PAPER_ABLATIONS = {
    "feedback": {None: (1, "Fig. 8: the feedback speeds learning up")},
    "n_recursive": {
        "FetchPush": (0, "Fig. 7: n does not significantly affect FetchPush"),
        None: (None, "Fig. 7: n = 1 dwindles late, larger n start lower"),
    },
}


@dataclasses.dataclass
class _PaperArm:
    """One arm of a panel of the paper table: its runs' test success, cut to the panel's cycles."""

    name: str
    settings: object
    seeds: list = dataclasses.field(default_factory=list)
    cycles: list = dataclasses.field(default_factory=list)  # per seed: [cycles] the rows' cycle numbers
    success: list = dataclasses.field(default_factory=list)  # per seed: [cycles] test success
    env_steps: list = dataclasses.field(default_factory=list)  # per seed: [cycles] env steps at each cycle's end
    test_rollouts: set = dataclasses.field(default_factory=set)
    retested: int = 0

    def cut(self, cycles: int) -> None:
        self.cycles = [c[:cycles] for c in self.cycles]
        self.success = [s[:cycles] for s in self.success]
        self.env_steps = [e[:cycles] for e in self.env_steps]

    def to_level(self, level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(cycles, env steps, censored)`` per seed to the first cycle testing >= ``level``; a seed
        that never did enters at its budget (its last cycle, its env steps), censored."""
        success = np.stack(self.success)
        reached = success >= level  # an untested cycle (NaN) reaches nothing
        first = np.where(reached.any(1), reached.argmax(1), success.shape[1] - 1)
        seeds = np.arange(len(success))
        return np.stack(self.cycles)[seeds, first], np.stack(self.env_steps)[seeds, first], ~reached.any(1)

    def final(self, cycles: int) -> np.ndarray:
        """Each seed's mean test success over its last ``cycles`` cycles (untested ones skipped; NaN
        for a seed that tested none of them)."""
        last = np.stack(self.success)[:, -cycles:]
        tested = np.isfinite(last)
        return np.where(tested.any(1), np.where(tested, last, 0.0).sum(1) / np.maximum(tested.sum(1), 1), np.nan)


def _in_paper(settings) -> bool:
    """Whether the paper reports the run's task: its numbers are for interval goals (DESIGN 4.2)."""
    return settings.task in PAPER_CYCLES and settings.get("goal_distribution") != "standard"


def paper_table(
    root: Path | Sequence[Path],
    *,
    out: Path | None = None,
    name: str = "paper_table",
    arms: Sequence[str] | None = None,
    success: str = "success_rate",
    levels: Sequence[float] = PAPER_TABLE_LEVELS,
    verdict_levels: Sequence[float] = VERDICT_LEVELS,
    final_cycles: int = 10,
    reps: int = seed_statistics.REPS,
    seed: int = 0,
    notes: Sequence[str] = (),
) -> str:
    """The paper's table at the paper's scale: per task, each arm's cycles and env steps to the
    test-success ``levels`` and its final success over seeds, the speed-up of the paper's claims
    with bootstrap intervals and a verdict, and the IQM of test success over cycles; writes
    ``<name>.md`` and ``<name>.png`` (the Fig. 6 analogue: HER and HERDT per task, the mean over
    seeds and the inter-quartile band) to ``out`` (default: the one root) and returns the table.

    An arm is an algorithm and protocol (``<algo>-<protocol>`` of :func:`run_name`, e.g.
    ``herdt,feedback=False-single-bufferfeed-xavier-bootclip-energy``), whichever root its seeds
    come from; a panel is a task and goal distribution (:func:`panel_name`). Every run of a panel
    is cut to the panel's shortest run, so that its arms compare at one budget. The claims are
    HERDT against HER of the same protocol (``HER / HERDT``, the paper's numbers from
    :data:`PAPER_CYCLES`) and each HERDT variant against HERDT (``variant / HERDT``, the paper's
    reading from :data:`PAPER_ABLATIONS`). The statistics are :mod:`recipes.seed_statistics`'.

    Args:
        root: one folder of run folders or several.

    Keyword Args:
        out (Path, optional): the folder for the files (needed for several roots).
        name (str): the files' stem. Defaults to ``paper_table``.
        arms (sequence of str, optional): only these arms, in this order (an arm no panel has is an
            error). Defaults to every arm.
        success (str): the ``metrics.csv`` column of test success: ``success_rate``, or
            ``success_rate_retest`` for the retests on more episodes (``recipes/retest.py``; a run without
            retests enters with its training's tests, and the table counts the runs that have them).
        levels (sequence of float): the test-success levels. Defaults to 0.5, 0.8 and 0.9.
        verdict_levels (sequence of float): the levels a verdict is read at, the first that either
            arm's median reaches (each one of ``levels``). Defaults to 0.9, then 0.5.
        final_cycles (int): the last cycles final success averages over. Defaults to 10.
        reps (int): bootstrap replicates of every interval.
        seed (int): the bootstrap's seed (the same runs give the same table).
        notes (sequence of str): lines printed under the title (e.g. the roots not published yet).

    Examples:
        >>> paper_table(["benchmarks/learning/push-interval-reference", "benchmarks/learning/paper-table"],
        ...             out=Path("benchmarks/figures"), success="success_rate_retest")  # doctest: +SKIP
    """
    levels = check_levels(levels)
    verdict_levels = tuple(float(level) for level in verdict_levels)
    if not verdict_levels or set(verdict_levels) - set(levels):
        raise ValueError(
            f"verdict_levels must be some of the table's levels {list(levels)}; got {list(verdict_levels)}."
        )
    if final_cycles < 1:
        raise ValueError(f"final_cycles must be at least 1; got {final_cycles}.")
    roots = as_roots(root)
    out = out_folder(roots, out, "the paper table")
    panels = _paper_arms(roots, arms, success)
    out.mkdir(parents=True, exist_ok=True)
    # the Fig. 6 analogue: HER and HERDT (the recipe's defaults) of each panel
    curves = {
        panel: {arm.name: arm.success for arm in panel_arms.values() if algo_name(arm.settings) in ("her", "herdt")}
        for panel, panel_arms in panels.items()
    }
    steps = {panel: {arm.name: arm.env_steps[0] for arm in panel_arms.values()} for panel, panel_arms in panels.items()}
    curves = {panel: drawn for panel, drawn in curves.items() if drawn}
    if curves:
        plots.plot_success_bands(
            curves,
            out / f"{name}.png",
            steps=steps,
            title=f"Fig. 6 analogue: mean test success over seeds (line), inter-quartile range (band); {success}",
        )
    interval = f"{100 * seed_statistics.CONFIDENCE:g}%"
    lines = [
        "# The paper's table: HER vs HERDT per task, over seeds",
        "",
        *notes,
        *([""] if notes else []),
        (
            f"Test success from `{success}`: the retest's on the cycles a run retested (recipes/retest.py), the "
            "training's test on the others and in the runs without retests."
            if success == RETEST_COLUMN
            else f"Test success from `{success}`: {METRIC_LABELS.get(success, success)}."
        ),
        f"Intervals: {interval}, percentile bootstrap over {reps} replicates (seed {seed}), each arm's seeds "
        "resampled on their own.",
        "",
    ]
    for panel, panel_arms in panels.items():
        lines += _paper_panel(
            panel,
            panel_arms,
            levels=levels,
            verdict_levels=verdict_levels,
            final_cycles=final_cycles,
            reps=reps,
            seed=seed,
        )
    lines += _paper_table_legend(final_cycles, interval, verdict_levels)
    table = "\n".join(lines) + "\n"
    (out / f"{name}.md").write_text(table)
    return table


def _paper_arms(roots: list[Path], arms: Sequence[str] | None, success: str) -> dict[str, dict[str, _PaperArm]]:
    """The runs of ``roots`` by panel and arm (``arms``' order, else the runs'), each panel's runs cut
    to its shortest."""
    panels: dict[str, dict[str, _PaperArm]] = {}
    for run in select_runs(roots):
        settings = run_settings(run)
        arm_name = f"{algo_name(settings)}-{protocol_name(settings)}"
        rows = read_metrics(Path(run["out_dir"]))
        if (arms is not None and arm_name not in arms) or not rows:
            continue
        column = success
        if column not in rows[0]:
            if column != RETEST_COLUMN:
                raise ValueError(f"{run['out_dir']} logs no {column!r}; its metrics.csv has {sorted(rows[0])}.")
            column = "success_rate"  # a run without retests: its training's tests
        arm = panels.setdefault(panel_name(run["task"], settings), {}).setdefault(
            arm_name, _PaperArm(arm_name, settings)
        )
        arm.seeds.append(run["seed"])
        arm.cycles.append(np.array([r["cycle"] for r in rows]))
        arm.success.append(np.array([r[column] for r in rows]))
        arm.env_steps.append(np.array([r["env_steps"] for r in rows]))
        arm.test_rollouts.add(int(settings.get("test_rollouts", Config.test_rollouts)))
        arm.retested += column == RETEST_COLUMN
    if arms is not None:
        unknown = set(arms) - {name for panel_arms in panels.values() for name in panel_arms}
        if unknown:
            raise ValueError(f"{', '.join(map(str, roots))} has no runs of the arms {sorted(unknown)}.")
        panels = {
            panel: {name: panel_arms[name] for name in arms if name in panel_arms}
            for panel, panel_arms in panels.items()
        }
    # the paper's order of the tasks (Sect. 4), then the others
    order = {task: i for i, task in enumerate(PAPER_CYCLES)}

    def paper_order(item) -> tuple[int, str]:
        task = next(iter(item[1].values())).settings.task
        return order.get(task, len(order)), item[0]

    panels = dict(sorted(panels.items(), key=paper_order))
    for panel_arms in panels.values():
        cycles = min(len(s) for arm in panel_arms.values() for s in arm.success)
        for arm in panel_arms.values():
            arm.cut(cycles)
    return panels


def _paper_claims(panel_arms: dict[str, _PaperArm]) -> list[tuple[_PaperArm, _PaperArm, str, str, int | None]]:
    """``(a, b, what, paper, direction)`` of each claim the panel's arms can test, the ratio being
    ``a / b`` in env steps: HER / HERDT of one protocol, each HERDT variant / HERDT."""
    claims = []
    by_algo = {(algo_name(arm.settings), protocol_name(arm.settings)): arm for arm in panel_arms.values()}
    for arm in panel_arms.values():
        s = arm.settings
        protocol = protocol_name(s)
        if s.algo != "herdt":
            continue
        if algo_name(s) == "herdt":
            her = by_algo.get(("her", protocol))
            if her is None:
                continue
            known = _in_paper(s)
            herdt_cycles, her_cycles = PAPER_CYCLES.get(s.task, (None, None))
            paper = (
                f"HER {her_cycles} / HERDT {herdt_cycles} cycles = {her_cycles / herdt_cycles:.2f}" if known else "-"
            )
            claims.append((her, arm, "HER / HERDT", paper, 1 if known else None))
            continue
        herdt = by_algo.get(("herdt", protocol))
        if herdt is None:
            continue
        defaults = config_dict(Config())["herdt"]
        changed = [k for k, v in s.herdt.items() if k in defaults and v != defaults[k]]
        ablation = PAPER_ABLATIONS.get(changed[0], {}) if len(changed) == 1 else {}
        direction, paper = ablation.get(s.task, ablation.get(None, (None, "-")))
        variant = algo_name(s).split(",", 1)[1]
        claims.append((arm, herdt, f"{variant} / HERDT", paper, direction))
    return claims


def _paper_panel(
    panel: str, panel_arms: dict[str, _PaperArm], *, levels, verdict_levels, final_cycles: int, reps: int, seed: int
) -> list[str]:
    """The paper table's section of one panel: the arms, the claims, the IQM over cycles."""
    cycles = len(next(iter(panel_arms.values())).success[0])
    final_cycles = min(final_cycles, cycles)
    lines = [f"## {panel}", "", f"Every run cut to {cycles} cycles (the panel's shortest run).", ""]
    header = (
        ["variant", "seeds", "test episodes", f"final success, last {final_cycles} cycles (median [IQR])"]
        + [f"{what} to {level:g} (median [IQR])" for what in ("cycles", "env steps") for level in levels]
        + ["paper: cycles to converge"]
    )
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    paper_index = {"her": 1, "herdt": 0}  # in PAPER_CYCLES' (HERDT, HER)
    for arm in panel_arms.values():
        final = arm.final(final_cycles)
        final_cell = "-" if np.isnan(final).any() else _quantile_cell(final, np.zeros(final.shape, bool), "{:.2f}")
        reached = [arm.to_level(level) for level in levels]
        cells = [_quantile_cell(r[index], r[2], fmt) for index, fmt in ((0, "{:g}"), (1, "{:.0f}")) for r in reached]
        rollouts = " / ".join(str(n) for n in sorted(arm.test_rollouts))
        tests = f"{rollouts}; retests on {arm.retested} of {len(arm.seeds)}" if arm.retested else rollouts
        which = paper_index.get(algo_name(arm.settings))
        paper_cell = (
            str(PAPER_CYCLES[arm.settings.task][which]) if _in_paper(arm.settings) and which is not None else "-"
        )
        lines.append(
            f"| {arm.name} | {len(arm.seeds)} ({_seed_list(arm.seeds)}) | {tests} | {final_cell} | "
            f"{' | '.join(cells)} | {paper_cell} |"
        )
    claims = _paper_claims(panel_arms)
    if claims:
        header = (
            ["A / B", "seeds (A / B)"]
            + [f"env steps to {level:g}, A / B [CI]" for level in levels]
            + ["paper", "P(B > A), final success [CI]", "verdict"]
        )
        lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for a, b, what, paper_cell, direction in claims:
            ratios = {}
            for level in levels:
                _, a_steps, a_censored = a.to_level(level)
                _, b_steps, b_censored = b.to_level(level)
                ratios[level] = seed_statistics.ratio_of_medians(
                    a_steps,
                    b_steps,
                    numerator_censored=a_censored,
                    denominator_censored=b_censored,
                    reps=reps,
                    seed=seed,
                )
            a_final, b_final = a.final(final_cycles), b.final(final_cycles)
            if np.isnan(a_final).any() or np.isnan(b_final).any():
                improvement = "-"
            else:
                p, low, high = seed_statistics.probability_of_improvement(
                    b_final[:, None], a_final[:, None], reps=reps, seed=seed
                )
                improvement = f"{p:.2f} [{low:.2f}, {high:.2f}]"
            lines.append(
                f"| {what} | {len(a.seeds)} / {len(b.seeds)} | "
                f"{' | '.join(ratios[level].format() for level in levels)} | {paper_cell} | {improvement} | "
                f"{_claim_verdict(ratios, verdict_levels, direction)} |"
            )
    lines += ["", *_iqm_rows(panel_arms, cycles, final_cycles, reps=reps, seed=seed), ""]
    return lines


def _claim_verdict(ratios: dict, verdict_levels: Sequence[float], direction: int | None) -> str:
    """The verdict at the first of ``verdict_levels`` that either arm's median reaches."""
    if direction is None:
        return "- (no direction to test)"
    for level in verdict_levels:
        if ratios[level].bound != "none":
            return f"{seed_statistics.verdict(ratios[level], direction=direction)} (at {level:g})"
    return f"{seed_statistics.NOT_REACHED} (by either, at {' or '.join(f'{level:g}' for level in verdict_levels)})"


def _iqm_rows(panel_arms: dict[str, _PaperArm], cycles: int, final_cycles: int, *, reps: int, seed: int) -> list[str]:
    """The IQM over seeds of each seed's mean test success in each quarter of the cycles and in
    the last ``final_cycles``, with stratified-bootstrap intervals."""
    edges = np.linspace(0, cycles, 5).round().astype(int)
    blocks = [(lo, hi) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo] + [(cycles - final_cycles, cycles)]
    header = (
        ["variant, IQM of test success [CI]"]
        + [f"cycles {lo + 1}-{hi}" for lo, hi in blocks[:-1]]
        + [f"last {final_cycles} cycles"]
    )
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for arm in panel_arms.values():
        success = np.stack(arm.success)
        tested = np.isfinite(success)
        # [seeds, blocks]: each seed's mean over the block's tested cycles (NaN where it has none)
        sums = np.stack([np.where(tested, success, 0.0)[:, lo:hi].sum(1) for lo, hi in blocks], 1)
        counts = np.stack([tested[:, lo:hi].sum(1) for lo, hi in blocks], 1)
        means = sums / np.where(counts > 0, counts, np.nan)
        complete = np.isfinite(means).all(0)
        cells = ["-"] * len(blocks)
        if complete.any():
            point, low, high = seed_statistics.iqm_interval(means[:, None, complete], reps=reps, seed=seed)
            for i, column in enumerate(np.flatnonzero(complete)):
                cells[column] = f"{point[i]:.2f} [{low[i]:.2f}, {high[i]:.2f}]"
        lines.append(f"| {arm.name} | {' | '.join(cells)} |")
    return lines


def _quantile_cell(values: np.ndarray, censored: np.ndarray, fmt: str) -> str:
    """``median [q1, q3]`` over seeds (the median alone for one seed), ``> x`` for a censored one."""
    quantiles, flagged = seed_statistics.censored_quantiles(values, censored)
    q1, median, q3 = (f"> {fmt.format(v)}" if flag else fmt.format(v) for v, flag in zip(quantiles, flagged))
    return median if len(values) == 1 else f"{median} [{q1}, {q3}]"


def _seed_list(seeds: Sequence[int]) -> str:
    """``0-2``, ``0-2, 5``: the seeds, consecutive runs as ranges."""
    seeds = sorted(seeds)
    spans: list[list[int]] = []
    for s in seeds:
        if spans and s == spans[-1][1] + 1:
            spans[-1][1] = s
        else:
            spans.append([s, s])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in spans)


def _paper_table_legend(final_cycles: int, interval: str, verdict_levels: Sequence[float]) -> list[str]:
    first, *rest = verdict_levels
    then = f", else {' or '.join(f'{level:g}' for level in rest)} where no median reaches it" if rest else ""
    return [
        "What the columns say:",
        "",
        "- *cycles / env steps to a level* (per arm): the first cycle whose test success reaches the level; a seed that "
        "never does enters at its budget (censored, not dropped). `> x`: that quantile rests on such a seed, the true one "
        "is later (a median `> x`: at least half the seeds did not get there; x is the budget, or for an even count of "
        "seeds the midpoint of a hit and a budget).",
        f"- *final success*: each seed's mean test success over its last {final_cycles} cycles; median [inter-quartile "
        "range] over seeds.",
        "- *A / B*: a claim of the paper: HER / HERDT of one protocol (HERDT gets there sooner), a HERDT variant / HERDT "
        "(the ablated piece helps, or does not matter).",
        f"- *env steps to a level, A / B [CI]*: median env steps of arm A over arm B's, with its {interval} "
        "percentile-bootstrap interval (each arm's seeds resampled, censored seeds at their budget). `≥`: A's median is "
        "censored, the ratio is a lower bound; `≤`: B's is, an upper bound; `-`: neither median got there.",
        "- *paper*: the paper's cycles to converge (Sect. 4; its HER / HERDT ratio), or what its ablation figure says.",
        "- *P(B > A)*: the probability that a seed of B ends above a seed of A in final success (ties a half; Agarwal et "
        "al. 2021), with its stratified-bootstrap interval (rliable).",
        f"- *verdict*: read at {first:g}{then}: *reproduced* where the ratio's interval lies on the paper's side of 1 (for "
        "a claim of no effect: contains 1), *not reproduced* where it contains 1, *reversed* where it lies on the other "
        "side; a bound counts only the way it bounds (and cannot show that there is no effect); `-`: the paper states "
        "no direction to test.",
        "- *IQM*: the interquartile mean over seeds of each seed's mean test success in the block of cycles, with its "
        "stratified-bootstrap interval (rliable); with fewer than 4 seeds it is the mean.",
    ]
