# The bundled model's architecture trained from scratch in one command, about 110 minutes
# of steps on a 2-core machine (2 threads: a median 0.60 s per iteration in stage 1, 0.59 s
# in stage 2), plus loading the data and validating: the cpu preset with the dense pose
# head whose votes see their own pixel (model.dense_pixels), a separate max-pooled
# PointNet for the pose features (no_dm, geo_pool), a mean+max-pooled RGB-D encoder,
# view-canonical end-over-end targets, lying instances drawn 4x and mask/crop
# augmentation. Stage 3 is off: fine-tuning everything after stage 2 lowered every val AP.
# Stage 1: 3,000 iterations, lr 3e-4, x0.1 at 2,200. Stage 2: 8,000 iterations, lr 3e-4,
# x0.1 at 5,000 (optim.stage2_decay_every), better on val than a 5,000-iteration stage 2.
# The measurements behind these choices are in docs/results.md (Design choices). The
# bundled weights came from a longer warm-started chain of these stages; docs/results.md
# compares the two.
model_preset: cpu
seed: 0
device: auto
model:
  pose_head: dense
  no_dm: true
  geo_pool: max
  flip_canonical: true
  dense_pixels: true
  rgbd_pool: mean+max
data:
  crop_size: 96
  shapes_per_category: 200
  rgbd_per_batch: 12
  lying_repeat: 4
  augment: true
  num_workers: 0
  val_instances: 200
augment:
  color: false
  depth_noise: false
schedule:
  stage1: 3000
  stage2: 8000
  stage3: 0
  batch_size: 16
  log_every: 50
  val_every: 3000
  checkpoint_every: 250
optim:
  lr: 0.0003
  decay_every: 2200
  stage2_decay_every: 5000
  stage3_lr_scale: 0.1
