# The bundled model's preset (6D rotation output, box term; see ModelConfig.preset("cpu")).
# At batch 8 = 4 RGB-D instances + 4 shapes, one CPU thread takes about 0.27 / 0.19 / 0.36 s
# per iteration in stages 1 / 2 / 3, so this schedule is about 110 minutes of steps.
# The bundled weights came from a warm-started chain of these stages (docs/results.md).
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
  stage2: 16000
  stage3: 3000
  batch_size: 8
  log_every: 50
  val_every: 4000
  checkpoint_every: 500
optim:
  lr: 0.0003
  decay_every: 12000
  stage3_lr_scale: 0.1
