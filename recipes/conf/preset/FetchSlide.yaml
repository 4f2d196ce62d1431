# @package _global_
# FetchSlide under the paper's protocol: its 100 cycles, the interval goals (HGG's) its experiments use.
task: FetchSlide
goal_distribution: interval
cycles: 100
