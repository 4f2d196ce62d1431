# @package _global_
# FetchPush under the paper's protocol: its 80 cycles, the interval goals (HGG's) its experiments use.
task: FetchPush
goal_distribution: interval
cycles: 80
