# The built-in instance segmenter (cass train-segmenter). About 0.44 s per iteration on one
# CPU thread (batch 8, 320x240 input, another job on the second core): the shipped model
# ran 3800 iterations in 28 minutes (--iterations 3800).
seed: 0
score_threshold: 0.3
model:
  widths: [16, 32, 48, 64, 96]
  decoder: [64, 48, 32, 24]
  head: 32
  out_stride: 4
input:
  width: 320
  height: 240
post:
  center_threshold: 0.1
  nms_kernel: 5
  top_k: 32
  min_pixels: 3
loss:
  semantic: 1.0
  foreground_weight: 3.0
  center: 200.0
  offset: 0.1
  sigma: 1.5
optim:
  lr: 2.0e-3
  weight_decay: 1.0e-4
  batch_size: 8
  warmup: 100
schedule:
  iterations: 4000
  log_every: 25
  checkpoint_every: 200
  eval_every: 1000
data:
  train_split: train
  eval_split: test
  val_split: val
  val_limit: 50
category:
  enabled: true
  width: 64
  points: 256
  sample_points: 512
  iterations: 2000
  batch_size: 64
  lr: 1.0e-3
  decay_at: 1400
  prob_weight: 0.5
  peak_weight: 0.0
