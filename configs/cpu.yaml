# The bundled model's preset: 89 minutes of steps on one CPU thread (0.25 / 0.18 / 0.36 s per
# iteration in stages 1 / 2 / 3 at batch 8 = 4 RGB-D instances + 4 shapes), see README.
# Override anything with --set, e.g. --set schedule.stage1=5000.
model_preset: cpu
seed: 0
device: auto
data:
  crop_size: 96
  shapes_per_category: 200
  rgbd_per_batch: 4
  augment: true
  num_workers: 0
  val_instances: 200
schedule:
  stage1: 9000
  stage2: 11000
  stage3: 3000
  batch_size: 8
  log_every: 50
  val_every: 4000
  checkpoint_every: 500
optim:
  lr: 0.0003
  decay_every: 8000
  stage3_lr_scale: 0.1
