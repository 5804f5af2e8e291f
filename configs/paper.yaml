# The paper's recipe (section 4.1) for a GPU: N = 1024, M = P = 500, batch 8, 80K / 80K / 40K
# iterations, Adam (0.9, 0.999) with weight decay 1e-6, every stage starting at lr 1e-4
# and decayed x0.1 every 40K iterations; L_CASS = CD + CD + KL (model preset `paper`:
# kl_weight 1, no rotation or box term, F_pho the average of N-channel pixel features, the
# global quaternion head); stage 1's batch of 8 mixes views and shapes at random (each
# place a view with probability 4 / 8); stages 2 and 3 train the pose on 8 views per step.
# What still differs from the paper, and why, is listed in docs/reproduction.md:
# - crops are not resized (data.resize: false) but placed in a 256 x 256 canvas of the
#   mean colour, as a batch needs one size; the boxes larger than that (about 15% of ours
#   at 640x480, margin included) are still resized down to it;
# - stage 3's batch holds 4 canonical shapes beside its 8 views, so L_CASS keeps its 3D
#   term (the paper does not say what a stage-3 batch holds);
# - the CNNs are trained from scratch (torchvision's pretrained ResNet cannot be used here);
# - the shared PointNet's BatchNorm keeps stage 1's statistics in stage 3 (the paper does
#   not say; each input would otherwise normalise it differently).
model_preset: paper
seed: 0
device: auto
amp: true
data:
  crop_size: 256
  resize: false
  shapes_per_category: 1000
  rgbd_per_batch: 4
  mixing: random
  pose_batch: 8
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
  stage3_lr_scale: 1.0
