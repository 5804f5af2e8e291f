# The paper's protocol (N = 1024, batch 8, 80K/80K/40K iterations, Adam 1e-4 decayed x0.1
# every 40K iterations, weight decay 1e-6): for a GPU.
model_preset: paper
seed: 0
device: auto
amp: true
data:
  crop_size: 192
  shapes_per_category: 1000
  rgbd_per_batch: 4
  augment: true
  num_workers: 4
  val_instances: 1000
schedule:
  stage1: 80000
  stage2: 80000
  stage3: 40000
  batch_size: 8
  log_every: 100
  val_every: 10000
  checkpoint_every: 2000
optim:
  lr: 0.0001
  decay_every: 40000
