"""The tiny budget the recipe tests train with: seconds per run, every component exercised."""

TINY = [
    "cycles=2",
    "episodes_per_cycle=2",
    "updates_per_episode=2",
    "batch_size=32",
    "warmup_steps=100",
    "test_rollouts=2",
    "buffer_size=2000",
    "hidden_size=32",
    "progress=false",
    "herdt.num_tracks=4",
    "herdt.population=4",
    "herdt.generations=2",
    "herdt.episodes_per_evaluation=2",
]
