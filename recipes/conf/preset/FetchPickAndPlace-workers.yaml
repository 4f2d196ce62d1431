# @package _global_
# preset=FetchPickAndPlace under the workers-equivalent protocol (protocol/workers.yaml), over 420 cycles.
defaults:
  - FetchPickAndPlace
  - override /protocol: workers
  - _self_

cycles: 420
