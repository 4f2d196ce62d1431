"""A committed run, re-made from its ``config.yaml``, repeats its first cycle to the last digit.

The learning results in benchmarks/learning are only worth their commands while the recipe
still produces them: a change that moves a random stream (the order of draws, an extra draw
while building something, another sampler) changes every number after it. This replays the
first cycle of the interval-Push HERDT run under the authors' settings (warm-up, curriculum,
energy replay, the buffer feed, Xavier, the bootstrap clip, the async test) and compares its
metrics row with the committed one, column by column, as written.
"""

import csv
import dataclasses
from pathlib import Path

import pytest

pytest.importorskip("gymnasium_robotics")

from recipes.run_folder import read_config  # noqa: E402
from recipes.train import train  # noqa: E402

LEARNING = Path(__file__).resolve().parents[2] / "benchmarks" / "learning"
COMMITTED = (
    LEARNING / "push-interval-reference" / "FetchPush-interval-herdt-single-bufferfeed-xavier-bootclip-energy-seed0"
)
#: what the first cycle's row says that the random streams decide (times and wall clock do not replay)
REPLAYED = (
    "env_steps",
    "success_rate",
    "train_success_rate",
    "moved_5cm",
    "towards_goal_cm",
    "clipped_share",
    "loss_actor",
    "loss_value",
    "curriculum_done",
    "curriculum_q",
)


def first_row(run_dir: Path) -> dict:
    with open(run_dir / "metrics.csv") as f:
        return next(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.fetch
def test_a_committed_run_replays_its_first_cycle_to_the_last_digit(tmp_path):
    cfg = dataclasses.replace(
        read_config(COMMITTED),
        out_dir=str(tmp_path / "replay"),
        cycles=1,
        resume=False,
        keep_policies=False,
        checkpoint_buffer=False,
        progress=False,
    )
    train(cfg)
    replayed, committed = first_row(tmp_path / "replay"), first_row(COMMITTED)
    assert {k: replayed[k] for k in REPLAYED} == {k: committed[k] for k in REPLAYED}
