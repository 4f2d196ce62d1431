# @package _global_
# FetchPickAndPlace under the paper's protocol: its 100 cycles, the interval goals (HGG's) its experiments use.
task: FetchPickAndPlace
goal_distribution: interval
cycles: 100
