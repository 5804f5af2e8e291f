# Seconds on a CPU: for tests and smoke runs, not for a usable model.
model_preset: tiny
seed: 0
data:
  crop_size: 32
  shapes_per_category: 4
  rgbd_per_batch: 2
  augment: true
  val_instances: 8
schedule:
  stage1: 6
  stage2: 6
  stage3: 4
  batch_size: 4
  log_every: 2
  val_every: 1000000
  checkpoint_every: 3
optim:
  lr: 0.001
  decay_every: 1000000
