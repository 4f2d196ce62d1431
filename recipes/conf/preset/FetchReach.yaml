# @package _global_
# FetchReach under the paper's protocol: its 15 cycles, the env's own goals.
task: FetchReach
cycles: 15
