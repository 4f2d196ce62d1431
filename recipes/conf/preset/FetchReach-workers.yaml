# @package _global_
# preset=FetchReach under the workers-equivalent protocol (protocol/workers.yaml), over 15 cycles.
defaults:
  - FetchReach
  - override /protocol: workers
  - _self_

cycles: 15
