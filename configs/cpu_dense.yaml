# The bundled model's architecture trained from scratch in one command, about 80 minutes
# of steps on this 2-core machine (2 threads, idle: about 0.6 s per iteration in both
# stages), plus loading the data and validating (87 minutes from config.yaml to
# model.pt in session 19, partly beside other jobs): the cpu
# preset with the dense pose head whose votes see their own pixel (model.dense_pixels), a
# separate max-pooled PointNet for the pose features (no_dm, geo_pool), a mean+max-pooled
# RGB-D encoder, view-canonical end-over-end targets, lying instances drawn 4x and
# mask/crop augmentation. Stage 3 is off: fine-tuning everything after stage 2 lowered
# every val AP (README). Stage 2 runs 5,000 iterations (lr 3e-4, 3e-5 from 2,200, 3e-6
# from 4,400): against 3,000 it raised all eight val APs of the network alone (session
# 19). The bundled weights came from a longer warm-started chain of these stages
# (README, "The bundled model"); the README compares the two.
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
  stage2: 5000
  stage3: 0
  batch_size: 16
  log_every: 50
  val_every: 3000
  checkpoint_every: 250
optim:
  lr: 0.0003
  decay_every: 2200
  stage3_lr_scale: 0.1
