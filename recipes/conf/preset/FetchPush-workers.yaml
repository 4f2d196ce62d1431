# @package _global_
# preset=FetchPush under the workers-equivalent protocol (protocol/workers.yaml), over 210 cycles.
defaults:
  - FetchPush
  - override /protocol: workers
  - _self_

cycles: 210
