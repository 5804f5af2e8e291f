# A model worth using after about 2 hours on a 2-core CPU (see README for the measured
# step time). Override anything with --set, e.g. --set schedule.stage1=20000.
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
  stage1: 10000
  stage2: 8000
  stage3: 4000
  batch_size: 8
  log_every: 50
  val_every: 2000
  checkpoint_every: 500
optim:
  lr: 0.0003
  decay_every: 8000
