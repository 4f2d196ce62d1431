# @package _global_
# The README's quick start: a short HERDT run on FetchReach, where every setting learns
# within 1-2 cycles (minutes on two cores).
task: FetchReach
algo: herdt
cycles: 4
episodes_per_cycle: 25
warmup_steps: 1000
test_rollouts: 20
buffer_size: 100000
herdt:
  num_tracks: 25
  population: 20
  generations: 10
  episodes_per_evaluation: 10
