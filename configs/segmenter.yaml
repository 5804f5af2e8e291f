# The built-in instance segmenter (cass train-segmenter), trained on the 20,000 train frames
# of data/cass20k (docs/training.md). On one CPU thread with another run on the second core:
# the cache of the split about 7 minutes, the 2D network's 6,000 iterations 60 minutes (about
# 0.55 s each, batch 8, 320x240 input), the category network's samples (the 2D network's
# detections on every train frame) 22 minutes and its 5,000 iterations 6 minutes.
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
  iterations: 6000
  log_every: 25
  checkpoint_every: 200
  eval_every: 2000
data:
  train_split: train
  eval_split: test
  val_split: val
  val_limit: 50
category:
  enabled: true
  width: 64
  points: 256
  table: false
  sample_points: 512
  iterations: 5000
  batch_size: 64
  lr: 1.0e-3
  decay_at: 3500
  prob_weight: 0.5
  peak_weight: 0.0
