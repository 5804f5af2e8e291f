# The end network (cass train-ends): the bundled ends.pt was trained with these values (the
# defaults) on the 3,000 train frames of data/cass: 4,607 bottles, cans and mugs, 806 of
# them lying, 3,000 iterations of batch 64 in 15.6 minutes on one CPU thread beside another
# job; `cass train-ends --data data/cass --threads 1` makes the same weights again, bit for
# bit. How often it chooses the right end, and why these values: docs/results.md (Design
# choices).
width: 128
points: 256
sample_points: 512
iterations: 3000
batch_size: 64
lr: 0.001
weight_decay: 1.0e-5
decay_at: 2100
lying_weight: 4.0
rotation_noise_deg: 6.0
translation_noise_m: 0.01
size_jitter: 0.15
color_jitter: 0.3
