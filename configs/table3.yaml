# Table 3 (and Table 1's CASS row) on a 2-core CPU: the paper's recipe (configs/paper.yaml:
# its losses, F_pho, random stage-1 mixing, 8 views per pose step, every stage at lr 1e-4
# decayed x0.1 halfway through stages 1 and 2, the global quaternion head) at the `cpu`
# widths (N = 256) and a tenth of the paper's iterations (one thread beside two other jobs:
# 0.6 / 1.3 / 1.8 s per iteration in stages 1 / 2 / 3, about 6 hours per run). Every row
# of the tables is this file plus one override (benchmarks/reproduce.py,
# docs/reproduction.md):
#   full      (none)                     w/o CASS  --set model.no_cass=true
#   w/o BM    --set model.no_bm=true     w/o DM    --set model.no_dm=true
#   w/o VAE   --set model.no_vae=true    NOCS      --set model.method=nocs
#   full, second seed  --set seed=1
# Differences from configs/paper.yaml, for the budget: N = 256 and the cpu widths, 8K / 8K /
# 4K iterations, crops resized to 96 px (unresized crops of our 640x480 frames are about
# 2.5x the pixels per step), 200 shapes per category.
model_preset: cpu
seed: 0
device: auto
model:
  rotation: quaternion
  box_weight: 0.0
  rot_weight: 0.0
  kl_weight: 1.0
  pose_pho_channels: 256
  pho_project: false
data:
  crop_size: 96
  shapes_per_category: 200
  rgbd_per_batch: 4
  mixing: random
  pose_batch: 8
  augment: true
  num_workers: 0
  val_instances: 200
schedule:
  stage1: 8000
  stage2: 8000
  stage3: 4000
  batch_size: 8
  log_every: 50
  val_every: 4000
  checkpoint_every: 250
optim:
  lr: 0.0001
  decay_every: 4000
  stage3_lr_scale: 1.0
