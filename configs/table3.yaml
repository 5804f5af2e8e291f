# Table 3 (and Table 1's CASS row) on a 2-core CPU: the paper's recipe (configs/paper.yaml:
# its F_pho, random stage-1 mixing, 8 views per pose step, every stage at lr 1e-4 decayed
# x0.1 halfway through stages 1 and 2, the global pose head) at the `cpu` widths (N = 256)
# and a tenth of the paper's iterations (one thread: about 4 hours per run). Every row of
# the tables is this file plus one override (benchmarks/reproduce.py,
# docs/reproduction.md):
#   full      (none)                     w/o CASS  --set model.no_cass=true
#   w/o BM    --set model.no_bm=true     w/o DM    --set model.no_dm=true
#   w/o VAE   --set model.no_vae=true    NOCS      --set model.method=nocs
#   full, second seed  --set seed=1
# Differences from configs/paper.yaml, for the budget: N = 256 and the cpu widths, 8K / 8K /
# 4K iterations, crops resized to 96 px (unresized crops of our 640x480 frames are about
# 2.5x the pixels per step), 200 shapes per category; and two that a run with the paper's
# losses showed it needs (docs/reproduction.md): the KL weight 1e-6 (at 1, against our
# Chamfer in square metres, the shapes collapsed), and the 6D rotation with the rotation
# term 0.05 (the quaternion head on L_pose alone learned no rotation in 8K iterations).
model_preset: cpu
seed: 0
device: auto
model:
  rotation: 6d
  box_weight: 0.0
  rot_weight: 0.05
  kl_weight: 1.0e-6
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
