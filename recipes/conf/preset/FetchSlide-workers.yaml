# @package _global_
# preset=FetchSlide under the workers-equivalent protocol (protocol/workers.yaml), over 420 cycles.
defaults:
  - FetchSlide
  - override /protocol: workers
  - _self_

cycles: 420
